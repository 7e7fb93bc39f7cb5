"""Start a team on this machine, one process per robot over Zenoh, and merge their outputs.

:func:`launch` picks a free loopback TCP port per robot, starts ``python -m motlee_graph node ...`` for each
(peer mode, multicast scouting off, each node listening on its port and connecting to its neighbours'),
waits for them, and merges their outputs into one spec output (:func:`~motlee_graph.runtime.output.merge_outputs`)
that ``motlee-graph evaluate LOG OUT`` scores. Every node runs in its own process group; on any error, a
timeout or Ctrl-C, every group still running is terminated, then killed, before :func:`launch` returns or
raises: no process is left behind.

Faults: the fault options (:class:`~motlee_graph.runtime.faults.FaultConfig`) go to every node; a
:class:`PartitionPlan` ``A-B:START:END`` gives each of A and B the mirror-image partition; a
:class:`CrashPlan` ``R:AT[:RESTART]`` makes robot R kill itself at AT seconds of the log and, when RESTART
is given, starts it again that many seconds later as its next generation (it rejoins the team).

Node files go to ``WORKDIR`` (default ``OUT.nodes/`` beside OUT): ``<robot>.mcap`` (``<robot>.g<n>.mcap`` for
restarts), their ``.stats.json`` and the node's log output ``.log``.

Authentication: the launch makes a fresh Ed25519 key pair per robot in ``WORKDIR/keys/`` (directory 0700,
private keys 0600; :mod:`motlee_graph.transport.auth`), passes each node the directory's path (never key
material on a command line, which ``ps`` shows) and removes the directory when the team is done.

Lifecycle: SIGTERM and SIGINT to the launcher are forwarded to every node's process group, the launcher
waits for them (then kills what is left) and raises :class:`LaunchInterrupted`. A node that dies (any exit
but 0 or a planned crash) does not stop the others: the team runs on without it, and at the end the
outputs, the dead node's journal included, are merged into OUT with run metadata ``incomplete`` naming the
dead node and its exit status; then :class:`LaunchError` is raised (its ``result`` holds the merge).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..config import Config, load_config
from ..config.loader import dump_yaml
from ..extras import require
from ..io import LogReader
from ..io.frames import config_path as config_beside
from ..io.frames import journal_path
from ..outputs import check_outputs
from ..transport.auth import generate_keys
from ..transport.zenoh import ZENOH_FEATURE
from .faults import FaultConfig, Partition
from .node import stats_path
from .output import MergeResult, merge_outputs

__all__ = [
    "CrashPlan",
    "LaunchError",
    "LaunchInterrupted",
    "LaunchOptions",
    "LaunchResult",
    "PartitionPlan",
    "free_port",
    "free_ports",
    "launch",
]

logger = logging.getLogger(__name__)


class LaunchError(RuntimeError):
    """A node failed or the team did not finish in time; says which and shows the end of its log.

    ``summary`` is the first line of the message (what a command line prints). ``pids`` lists every process
    the launch started (all of them ended by the time this is raised). ``result`` is the
    :class:`LaunchResult` of the merge of the nodes that ran, marked incomplete, when a node died and
    others left outputs; None otherwise (no output was written)."""

    pids: tuple[int, ...] = ()
    result: LaunchResult | None = None

    @property
    def summary(self) -> str:
        return str(self).splitlines()[0] if str(self) else type(self).__name__


class LaunchInterrupted(LaunchError):
    """The launcher got SIGTERM or SIGINT (``signum``); every node was stopped, no output was written."""

    def __init__(self, signum: int):
        super().__init__(f"interrupted by {signal.Signals(signum).name}; every node was stopped")
        self.signum = signum


@dataclass(frozen=True)
class CrashPlan:
    """Robot ``robot`` crashes at ``at`` seconds of the log; it restarts ``restart_after`` s later (None: never)."""

    robot: str
    at: float
    restart_after: float | None = None

    @classmethod
    def parse(cls, text: str) -> CrashPlan:
        """``ROBOT:AT`` or ``ROBOT:AT:RESTART`` (seconds), e.g. ``r0:5:1``."""
        parts = text.split(":")
        if len(parts) not in (2, 3) or not parts[0]:
            raise ValueError(f"crash {text!r}: expected ROBOT:AT[:RESTART], e.g. r0:5:1")
        try:
            restart = float(parts[2]) if len(parts) == 3 else None
            plan = cls(parts[0], float(parts[1]), restart)
        except ValueError as error:
            raise ValueError(f"crash {text!r}: {error}") from None
        if plan.at < 0 or (restart is not None and restart < 0):
            raise ValueError(f"crash {text!r}: times must be >= 0")
        return plan


@dataclass(frozen=True)
class PartitionPlan:
    """Robots ``a`` and ``b`` cannot talk for messages stamped in ``[start, end)`` s after the first frame."""

    a: str
    b: str
    start: float
    end: float

    @classmethod
    def parse(cls, text: str) -> PartitionPlan:
        """``A-B:START:END``, e.g. ``r0-r1:5:12``."""
        try:
            pair, start, end = text.split(":")
            a, b = pair.split("-")
            plan = cls(a, b, float(start), float(end))
            Partition(b, plan.start, plan.end)  # validates the window
        except ValueError as error:
            raise ValueError(f"partition {text!r}: expected A-B:START:END, e.g. r0-r1:5:12 ({error})") from None
        return plan


@dataclass(frozen=True)
class LaunchOptions:
    """A team run. ``timeout`` [s] bounds the whole run (None: no bound)."""

    log: Path
    output: Path
    method: str = "graph"
    config: str | Path | dict | Config | None = None
    faults: FaultConfig = field(default_factory=FaultConfig)
    partitions: tuple[PartitionPlan, ...] = ()
    crashes: tuple[CrashPlan, ...] = ()
    pace: float = 0.0
    workdir: Path | None = None
    timeout: float | None = None
    zenoh_config: str | None = None
    host: str = "127.0.0.1"
    python: str = sys.executable
    verbose: int = 0
    node_args: tuple[str, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "log", Path(self.log))
        object.__setattr__(self, "output", Path(self.output))
        object.__setattr__(self, "partitions", tuple(self.partitions))
        object.__setattr__(self, "crashes", tuple(self.crashes))
        object.__setattr__(self, "node_args", tuple(self.node_args))


@dataclass(frozen=True)
class LaunchResult:
    """The merged output and every node run's statistics (``NodeResult.to_dict()``), in start order."""

    output: Path
    config_path: Path
    workdir: Path
    wall_time: float
    merge: MergeResult | None
    """None when no node left an output (every node died; see :class:`LaunchError`)."""
    nodes: tuple[dict, ...]
    pids: tuple[int, ...] = ()

    def bytes_per_robot_per_second(self) -> dict[str, float]:
        """Payload bytes each robot sent per second of log (over all its runs)."""
        sent: dict[str, float] = {}
        seconds: dict[str, float] = {}
        for node in self.nodes:
            sent[node["robot"]] = sent.get(node["robot"], 0.0) + sum(node["bytes_sent"].values())
            seconds[node["robot"]] = seconds.get(node["robot"], 0.0) + node["log_seconds"]
        return {r: sent[r] / seconds[r] if seconds[r] > 0 else 0.0 for r in sent}

    def totals(self, key: str) -> dict[str, int]:
        """Sum of a per-node counter (e.g. ``late``, ``deadline_misses``, ``transport_rejected``) per robot."""
        out: dict[str, int] = {}
        for node in self.nodes:
            out[node["robot"]] = out.get(node["robot"], 0) + sum(node[key].values())
        return out


_EPHEMERAL_RANGE = Path("/proc/sys/net/ipv4/ip_local_port_range")
_LOWEST_LISTEN_PORT = 10000


def _listen_ports() -> range:
    """Ports to listen on: those below the kernel's ephemeral range, from which outgoing connections take
    their source ports. A peer that keeps dialling a port nobody listens on yet can take that port as its
    own source port (on loopback it can even connect to itself), and the listener then fails with "address
    already in use". Empty when the range is unknown or leaves no room below it."""
    try:
        low = int(_EPHEMERAL_RANGE.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return range(0)
    return range(_LOWEST_LISTEN_PORT, low) if low > _LOWEST_LISTEN_PORT else range(0)


def _bindable(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True


def free_ports(count: int, host: str = "127.0.0.1") -> list[int]:
    """``count`` distinct TCP ports that are free now on ``host``, below the ephemeral range when there is
    room (see :func:`_listen_ports`), else any free ports the kernel hands out. The scan starts at an offset
    derived from the process id, so that concurrent launches rarely try the same ports."""
    candidates = _listen_ports()
    ports: list[int] = []
    if len(candidates):
        start = (os.getpid() * 7919) % len(candidates)
        for step in range(len(candidates)):
            port = candidates[(start + step) % len(candidates)]
            if _bindable(host, port):
                ports.append(port)
                if len(ports) == count:
                    return ports
    while len(ports) < count:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.bind((host, 0))
            port = sock.getsockname()[1]
        if port not in ports:
            ports.append(port)
    return ports


def free_port(host: str = "127.0.0.1") -> int:
    """One port of :func:`free_ports`."""
    return free_ports(1, host)[0]


@dataclass
class _Run:
    robot: str
    generation: int
    output: Path
    log_file: Path
    process: subprocess.Popen
    crash_at: float | None
    started: float
    exited: float | None = None


def _terminate(runs: list[_Run], grace: float = 3.0, signum: int = signal.SIGTERM) -> None:
    """Send ``signum`` to every process group still running, then SIGKILL what is left after ``grace`` s."""
    live = [r for r in runs if r.process.poll() is None]
    for run in live:
        try:
            os.killpg(run.process.pid, signum)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + grace
    for run in live:
        try:
            run.process.wait(max(deadline - time.monotonic(), 0.01))
        except subprocess.TimeoutExpired:
            pass
    for run in runs:
        # the group too: a node's children (if any) go with it
        try:
            os.killpg(run.process.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            run.process.wait(5)
        except subprocess.TimeoutExpired:
            logger.error("process %d (%s) did not exit after SIGKILL", run.process.pid, run.robot)


def _tail(path: Path, lines: int = 15) -> str:
    try:
        text = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join(text[-lines:])


def _check_plans(options: LaunchOptions, robots: tuple[str, ...]) -> None:
    for plan in options.crashes:
        if plan.robot not in robots:
            raise ValueError(f"crash plan for {plan.robot!r}, which is not in the scenario's robots {list(robots)}")
    for plan in options.partitions:
        for robot in (plan.a, plan.b):
            if robot not in robots:
                raise ValueError(f"partition of {robot!r}, which is not in the scenario's robots {list(robots)}")


def _node_command(
    options: LaunchOptions,
    scenario,
    robot: str,
    generation: int,
    out: Path,
    crash_at: float | None,
    endpoint: dict[str, str],
    config_path: Path,
    keys: Path,
) -> list[str]:
    """The ``motlee-graph node`` command line of one robot's process (the keys by directory, never by value)."""
    args = [options.python, "-m", "motlee_graph", *["-v"] * options.verbose]
    args += ["node", "--robot", robot, "--log", str(options.log), "--transport", "zenoh"]
    args += ["--output", str(out), "--method", options.method, "--config", str(config_path), "--keys", str(keys)]
    args += ["--listen", endpoint[robot]]
    for neighbor in scenario.neighbors(robot):
        args += ["--connect", endpoint[neighbor]]
    args += ["--generation", str(generation)]
    if options.zenoh_config:
        args += ["--zenoh-config", str(options.zenoh_config)]
    faults = options.faults
    args += ["--drop-probability", repr(faults.drop_probability), "--fault-seed", str(faults.seed)]
    args += ["--delay", repr(faults.delay), "--jitter", repr(faults.jitter)]
    if faults.wait_on_loss:
        args += ["--wait-on-loss"]
    partitions = list(faults.partitions)
    for plan in options.partitions:
        if robot == plan.a:
            partitions.append(Partition(plan.b, plan.start, plan.end))
        elif robot == plan.b:
            partitions.append(Partition(plan.a, plan.start, plan.end))
    for partition in partitions:
        args += ["--partition", f"{partition.peer}:{partition.start!r}:{partition.end!r}"]
    if options.pace:
        args += ["--pace", repr(options.pace)]
    if crash_at is not None:
        args += ["--crash-at", repr(crash_at)]
    return args + list(options.node_args)


def _collect(runs: list[_Run]) -> tuple[dict[str, list[Path]], list[dict]]:
    """Per robot, its node outputs (oldest run first), and every node's statistics."""
    outputs: dict[str, list[Path]] = {}
    nodes = []
    for run in runs:
        if run.output.exists() or journal_path(run.output).exists():  # a node that died left only its journal
            outputs.setdefault(run.robot, []).append(run.output)
        stats = stats_path(run.output)
        if stats.exists():
            nodes.append(json.loads(stats.read_text()))
    return outputs, nodes


def _exit_status(code: int) -> str:
    """``code 2``, or ``signal SIGKILL`` for a process a signal ended (Popen's negative return codes)."""
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"code {code}"


class _Signals:
    """While a launch runs in the main thread, the first SIGTERM or SIGINT raises :class:`LaunchInterrupted`
    in it (so that the ``finally`` of :func:`launch` stops every node); later ones are ignored, so that they
    cannot cut that cleanup short. The previous handlers come back after."""

    def __enter__(self):
        self._previous = {}
        self._fired = False
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGTERM, signal.SIGINT):
                self._previous[signum] = signal.signal(signum, self._raise)
        return self

    def _raise(self, signum, frame):
        if not self._fired:
            self._fired = True
            raise LaunchInterrupted(signum)

    def quiet(self) -> None:
        """From now on (the cleanup), signals are ignored."""
        self._fired = True

    def __exit__(self, *exc):
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


def _prepare(options: LaunchOptions, robots) -> tuple[Path, Path, Path]:
    """The node directory, the resolved config beside OUT, and a fresh key directory for the team."""
    output = options.output
    config_path = config_beside(output)
    config_source = options.config if isinstance(options.config, str | Path) else None
    check_outputs([output, config_path], [options.log, config_source])  # before any node starts
    output.parent.mkdir(parents=True, exist_ok=True)
    workdir = options.workdir or output.with_name(output.name + ".nodes")
    workdir.mkdir(parents=True, exist_ok=True)
    dump_yaml(load_config(options.config), config_path)
    keys = workdir / "keys"
    shutil.rmtree(keys, ignore_errors=True)  # keys of an earlier launch into this directory
    generate_keys(keys, robots)
    return workdir, config_path, keys


def launch(options: LaunchOptions) -> LaunchResult:
    """Run the team of ``options.log`` as one process per robot and merge their outputs into ``options.output``.

    The supervision loop is one piece on purpose: it starts the nodes, restarts the planned crashes, notes
    every node that dies otherwise (the others go on), and always ends every process it started."""
    started = time.monotonic()
    require("zenoh", "zenoh", ZENOH_FEATURE)  # here, not in every child process
    scenario = LogReader(options.log, groundtruth=False).scenario
    robots = scenario.robots
    _check_plans(options, robots)
    workdir, config_path, keys = _prepare(options, robots)
    ports = dict(zip(robots, free_ports(len(robots), options.host), strict=True))
    endpoint = {r: f"tcp/{options.host}:{p}" for r, p in ports.items()}
    crash_of = {plan.robot: plan for plan in options.crashes}
    runs: list[_Run] = []
    failures: list[tuple[_Run, int]] = []

    def start(robot: str, generation: int) -> _Run:
        name = robot if generation == 0 else f"{robot}.g{generation}"
        out = workdir / f"{name}.mcap"
        for stale in (out, stats_path(out), journal_path(out)):
            stale.unlink(missing_ok=True)
        log_file = workdir / f"{name}.log"
        plan = crash_of.get(robot)
        crash_at = plan.at if plan is not None and generation == 0 else None
        command = _node_command(options, scenario, robot, generation, out, crash_at, endpoint, config_path, keys)
        with log_file.open("w") as stream:
            process = subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=stream,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # its own process group, so that cleanup reaches everything it starts
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
        run = _Run(robot, generation, out, log_file, process, crash_at, time.monotonic())
        runs.append(run)
        logger.info("started %s (generation %d, pid %d) on %s", robot, generation, process.pid, endpoint[robot])
        return run

    restarts: list[tuple[float, str, int]] = []
    forward = signal.SIGTERM
    try:
        with _Signals() as signals:
            try:
                for robot in robots:
                    start(robot, 0)
                while True:
                    now = time.monotonic()
                    if options.timeout is not None and now - started > options.timeout:
                        running = [r.robot for r in runs if r.process.poll() is None]
                        raise LaunchError(
                            f"the team did not finish within {options.timeout:.0f} s (still running: {running})"
                        )
                    for due, robot, generation in [r for r in restarts if r[0] <= now]:
                        restarts.remove((due, robot, generation))
                        start(robot, generation)
                    for run in runs:
                        if run.exited is not None or run.process.poll() is None:
                            continue
                        run.exited = now
                        code = run.process.returncode
                        if code == 0:
                            logger.info("%s (generation %d) finished", run.robot, run.generation)
                        elif code == -signal.SIGKILL and run.crash_at is not None:
                            plan = crash_of[run.robot]
                            logger.info("%s crashed as planned at %.1f s of the log", run.robot, plan.at)
                            if plan.restart_after is not None:
                                restarts.append((now + plan.restart_after, run.robot, run.generation + 1))
                        else:
                            logger.error(
                                "node %s (generation %d) exited with %s; the others go on",
                                run.robot,
                                run.generation,
                                _exit_status(code),
                            )
                            failures.append((run, code))
                    if not restarts and all(r.process.poll() is not None for r in runs):
                        break
                    time.sleep(0.05)
            except LaunchInterrupted as interrupt:
                forward = interrupt.signum
                raise
            finally:
                signals.quiet()
                _terminate(runs, signum=forward)
    except LaunchError as error:
        error.pids = tuple(r.process.pid for r in runs)
        raise
    finally:
        shutil.rmtree(keys, ignore_errors=True)  # the keys of a local run are good for this run only
    outputs, nodes = _collect(runs)
    incomplete = "; ".join(f"{r.robot} (generation {r.generation}) exited with {_exit_status(c)}" for r, c in failures)
    merge = merge_outputs(options.log, outputs, options.output, incomplete=incomplete or None) if outputs else None
    result = LaunchResult(
        output=options.output,
        config_path=config_path,
        workdir=workdir,
        wall_time=time.monotonic() - started,
        merge=merge,
        nodes=tuple(nodes),
        pids=tuple(r.process.pid for r in runs),
    )
    if failures:
        raise _node_failure(failures, result)
    return result


def _node_failure(failures: list[tuple[_Run, int]], result: LaunchResult) -> LaunchError:
    """The error of a launch in which nodes died: one summary line, then the end of the first one's log."""
    first = failures[0][0]
    merged = (
        f"the other nodes' outputs are merged into {result.output}, marked incomplete"
        if result.merge is not None
        else "no node left an output, nothing was merged"
    )
    names = ", ".join(f"{r.robot} (generation {r.generation}) exited with {_exit_status(c)}" for r, c in failures)
    error = LaunchError(
        f"node {names}; {merged}; see {first.log_file}\nend of {first.log_file}:\n{_tail(first.log_file)}"
    )
    error.pids = result.pids
    error.result = result
    return error
