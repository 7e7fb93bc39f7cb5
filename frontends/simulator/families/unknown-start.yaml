# mobile with no initial alignment (/scenario.initial_alignment is null): the robots must find each other's
# frames from what they see. Variant "landmarks" keeps mobile's cones (seed s is mobile's seed s but for the
# initial alignment); "no-landmarks" has none, so only the pedestrians can align the frames.
name: unknown-start
description: mobile with initial_alignment null, with and without cones
extends: mobile
scenario:
  initial_alignment: {publish: false}
variants:
  landmarks: {}
  no-landmarks: {cones.count: 0}
