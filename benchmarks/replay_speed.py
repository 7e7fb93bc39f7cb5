"""Benchmark: this version against a previous release, run in the same invocation on the same machine.

1. The whole replay of a bundled log per method: CPU seconds of ``replay(LOG, METHOD, OUT)``, its breakdown
   by stage (read: ``read_log``; track: the tracker and the landmark map; align: the aligners; write: the
   output writer; other: the rest of the frame loop, i.e. robots, team and transport), the log seconds replayed
   per CPU second ("x real time"), the whole process's CPU (interpreter start and imports included), and
   whether both versions wrote the same output messages (the digest of ``tests/test_replay_digests.py``).
2. The tracker's CPU time per robot per frame at 3 x 4, 6 x 32 and 20 x 100 (robots x people), with the
   workload of ``benchmarks/tracker_speed.py`` (this version's file, run against each version's library).

Every figure is also given as the ratio this version / reference (below 1: faster). The reference is checked
out into a temporary ``git worktree`` (commit ``--reference``, default c9c082e, the previous release) and run
with the same interpreter in a subprocess whose ``sys.path`` starts at that checkout, with the editable
install's finder removed; each subprocess prints the ``motlee_graph`` file it imported, and the table names
both. Runs of the two versions alternate, and each figure is the median over ``--repeats`` runs.

Usage: ``.venv/bin/python benchmarks/replay_speed.py [--log data/mobile.mcap] [--methods graph none]
[--repeats 3] [--reference c9c082e] [--output docs/results/replay_speed.md]``.
"""

from __future__ import annotations

import argparse
import json
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TRACKER_SCRIPT = ROOT / "benchmarks" / "tracker_speed.py"
SIZES = ((3, 4, 200), (6, 32, 200), (20, 100, 40))  # robots, people, frames (the first 20 are not timed)
STAGES = ("read", "track", "align", "write")
IMPORTED: dict[str, set[str]] = {}  # per version, the motlee_graph files its subprocesses imported

# Runs in a fresh interpreter: argv[1] the checkout to import motlee_graph from, argv[2] the job (JSON).
CHILD = r"""
import hashlib, importlib, inspect, json, sys, time
root, job = sys.argv[1], json.loads(sys.argv[2])
sys.meta_path[:] = [f for f in sys.meta_path if "Editable" not in getattr(f, "__name__", type(f).__name__)]
sys.path.insert(0, root)
import motlee_graph
if not motlee_graph.__file__.startswith(root):
    raise SystemExit(f"imported {motlee_graph.__file__}, not the code under {root}")
result = {"module": motlee_graph.__file__}

if job["kind"] == "tracker":
    sys.path.insert(1, str(__import__("pathlib").Path(job["script"]).parent))
    spec = importlib.util.spec_from_file_location("tracker_speed_workload", job["script"])
    workload = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(workload)
    result["ms"] = workload.run(job["robots"], job["people"], job["frames"], clock=time.process_time)
    print(json.dumps(result))
    raise SystemExit

seconds = dict.fromkeys(("read", "track", "align", "write"), 0.0)
depth = dict.fromkeys(seconds, 0)

def timed(function, stage):
    def wrapper(*args, **kwargs):
        depth[stage] += 1
        tic = time.process_time()
        try:
            return function(*args, **kwargs)
        finally:
            depth[stage] -= 1
            if not depth[stage]:  # the outermost call of the stage counts
                seconds[stage] += time.process_time() - tic
    return wrapper

def wrap(cls, names, stage):
    for name in names:
        if name in vars(cls):
            setattr(cls, name, timed(vars(cls)[name], stage))

replay_module = importlib.import_module("motlee_graph.replay")
replay_module.read_log = timed(replay_module.read_log, "read")
tracker = importlib.import_module("motlee_graph.tracking.tracker").KCFTracker
wrap(tracker, ("begin_frame", "exchange_for", "fuse", "confirmed_tracks", "provisional_tracks"), "track")
wrap(importlib.import_module("motlee_graph.mapping.landmarks").LandmarkMap, ("update", "entries"), "track")
base = importlib.import_module("motlee_graph.alignment.base").Aligner
for name in ("arun", "fixed", "graph"):
    for cls in vars(importlib.import_module(f"motlee_graph.alignment.{name}")).values():
        if inspect.isclass(cls) and issubclass(cls, base):
            wrap(cls, ("update", "estimate", "take_updated", "on_frame", "on_maps", "on_detections"), "align")
writer = importlib.import_module("motlee_graph.io.writer").LogWriter
wrap(writer, ("__init__", "write", "close"), "write")
try:
    wrap(importlib.import_module("motlee_graph.io.frames").FrameWriter, ("__init__", "write_frame", "close"), "write")
except ImportError:
    pass  # an older layout: the replay writes through LogWriter itself

tic, wall = time.process_time(), time.perf_counter()
replayed = replay_module.replay(job["log"], job["method"], job["output"])
result["cpu"] = time.process_time() - tic
result["wall"] = time.perf_counter() - wall
result["log_duration"] = replayed.log_duration
result["stages"] = seconds
from mcap.reader import make_reader
digest = hashlib.sha256()
with open(job["output"], "rb") as stream:
    for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
        digest.update(channel.topic.encode() + b"\0" + str(message.log_time).encode() + b"\0" + message.data + b"\0")
result["digest"] = digest.hexdigest()
print(json.dumps(result))
"""


def run_child(root: Path, job: dict, scratch: Path) -> dict:
    """One job in a fresh interpreter importing ``root``'s code; adds the whole process's CPU seconds."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(root), json.dumps(job)],
        cwd=scratch,  # not the repository: '' on sys.path must not find this version's package
        capture_output=True,
        text=True,
        check=False,
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode:
        raise RuntimeError(f"{root}: job {job} failed:\n{done.stderr[-3000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    result["process_cpu"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    IMPORTED.setdefault(str(root), set()).add(result["module"])
    return result


def alternate(versions: dict[str, Path], job: dict, repeats: int, scratch: Path) -> dict[str, list[dict]]:
    """``repeats`` runs of ``job`` per version, alternating (and swapping which goes first each round)."""
    runs: dict[str, list[dict]] = {name: [] for name in versions}
    names = list(versions)
    for round_ in range(repeats):
        for name in names if round_ % 2 == 0 else names[::-1]:
            out = dict(job)
            if "output" in job:
                out["output"] = str(scratch / f"{name}-{job['method']}.mcap")
            runs[name].append(run_child(versions[name], out, scratch))
    return runs


def median(runs: list[dict], key) -> float:
    return statistics.median(key(run) for run in runs)


def replay_rows(log: Path, methods: list[str], versions: dict[str, Path], repeats: int, scratch: Path) -> list[str]:
    lines = [
        "| method | version | replay CPU [s] | x real time | read | track | align | write | other | process CPU [s] "
        "| outputs |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for method in methods:
        runs = alternate(
            versions, {"kind": "replay", "log": str(log), "method": method, "output": ""}, repeats, scratch
        )
        digests = {name: {run["digest"] for run in version_runs} for name, version_runs in runs.items()}
        same = "equal" if len(set.union(*digests.values())) == 1 else "DIFFERENT"
        figures = {}
        for name, version_runs in runs.items():
            cpu = median(version_runs, lambda r: r["cpu"])
            stages = {s: median(version_runs, lambda r, s=s: r["stages"][s]) for s in STAGES}
            figures[name] = {
                "cpu": cpu,
                **stages,
                "other": cpu - sum(stages.values()),
                "process": median(version_runs, lambda r: r["process_cpu"]),
                "rt": version_runs[0]["log_duration"] / cpu,
            }
        this, reference = figures["this"], figures["reference"]
        for name, f in figures.items():
            cells = [f"{f[k]:.2f}" for k in ("cpu", "rt", *STAGES, "other", "process")]
            lines.append(f"| {method} | {name} | " + " | ".join(cells) + f" | {same} |")
        ratios = [f"{this[k] / reference[k]:.2f}" if reference[k] else "" for k in ("cpu", "rt", *STAGES, "other")]
        ratios.append(f"{this['process'] / reference['process']:.2f}")
        lines.append(f"| {method} | ratio | " + " | ".join(ratios) + " | |")
    return lines


def tracker_rows(versions: dict[str, Path], repeats: int, scratch: Path) -> list[str]:
    lines = [
        "| robots | people | this [ms] | reference [ms] | ratio |",
        "|---:|---:|---:|---:|---:|",
    ]
    for robots, people, frames in SIZES:
        job = {"kind": "tracker", "robots": robots, "people": people, "frames": frames, "script": str(TRACKER_SCRIPT)}
        runs = alternate(versions, job, repeats if robots * people < 500 else 1, scratch)
        this, reference = (median(runs[name], lambda r: r["ms"]) for name in ("this", "reference"))
        lines.append(f"| {robots} | {people} | {this:.3f} | {reference:.3f} | {this / reference:.2f} |")
    return lines


def checkout(commit: str, where: Path) -> Path:
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(where), commit], check=True, capture_output=True
    )
    return where


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", type=Path, default=ROOT / "data" / "mobile.mcap")
    parser.add_argument("--methods", nargs="+", default=["graph"])
    parser.add_argument("--repeats", type=int, default=3, help="median over this many runs per version")
    parser.add_argument("--reference", default="c9c082e", help="the commit to compare with (the previous release)")
    parser.add_argument("--reference-root", type=Path, help="an existing checkout of it (else a temporary worktree)")
    parser.add_argument("--skip-tracker", action="store_true")
    parser.add_argument("--output", type=Path, help="also write the tables (markdown) there")
    args = parser.parse_args()
    # a terminated benchmark still kills its subprocess and removes its worktree (run and finally below)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    with tempfile.TemporaryDirectory(prefix="replay-speed-") as scratch_name:
        scratch = Path(scratch_name)
        reference = args.reference_root or checkout(args.reference, scratch / "reference")
        try:
            versions = {"this": ROOT, "reference": reference.resolve()}
            lines = [
                f"Log `{args.log.name}`; reference {args.reference} at `{versions['reference']}`; median of "
                f"{args.repeats} alternating runs; CPU seconds of the calling process.",
                "",
            ]
            lines += replay_rows(args.log.resolve(), args.methods, versions, args.repeats, scratch)
            if not args.skip_tracker:
                lines += ["", "Tracker per robot per frame (`benchmarks/tracker_speed.py`'s workload):", ""]
                lines += tracker_rows(versions, args.repeats, scratch)
        finally:
            if args.reference_root is None:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(reference)], check=False)
    lines.append("")
    for name, root in versions.items():
        lines.append(f"- {name} imported {', '.join(sorted(IMPORTED.get(str(root), ())))}")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.output is not None:
        args.output.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
