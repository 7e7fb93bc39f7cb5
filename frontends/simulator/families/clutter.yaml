# mobile with a cluttered, unreliable person detector: 0.3-1 false alarms per robot per frame and a detection
# probability of 0.7-0.9. Everything else is drawn as in mobile (the same draws for the same seed).
name: clutter
description: mobile with 0.3-1 false alarms per robot per frame, detection probability 0.7-0.9
extends: mobile
parameters:
  sensor.false_alarm_rate: [0.3, 1.0]
  sensor.person.detection_probability: [0.7, 0.9]
