# Three obstacles placed so that the path must weave between them: under the
# first, over the second, under the third. The obstacle metric is made more
# local (a = 1e-3 m^3 instead of 1: with y in metres, a = 1 acts ~0.2 m away
# and pushes the path under all three; 1e-3 m^3 is a = 0.037 in units of the
# 0.3 m radius, about the library's default 0.04). Otherwise the paper's
# scenario.
# Units: m, s, rad.
duration: 10.0
time_step: 0.001
control_period: 0.001
sphere:
  center: [0.7, 0.0, 0.5]
  radius: 0.3
start: {direction: [-1, 1, 1]}
goal: {direction: [-1, -1, 1]}
obstacles:
  - center: {direction: [-1, 0.5, 1.1]}
    radius: 0.04
  - center: {direction: [-1, 0.0, 0.72]}
    radius: 0.04
  - center: {direction: [-1, -0.5, 1.1]}
    radius: 0.04
tasks:
  attractor: {stiffness: 10.0, damping: 0.0, weight: 1.0, potential: geodesic}
  sphere_damping: {damping: 5.0, weight: 1.0}
  obstacle: {a: 0.001, b: 3.0, weight: 1.0, length_scale: 1.0}
