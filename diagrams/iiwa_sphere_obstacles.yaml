# The paper's scenario (Fichera & Billard, Sec. 4; values from ../shared/NOTES.md):
# the iiwa14's tool point follows a second-order DS on a sphere around one
# obstacle, tool z-axis at the sphere's centre. Units: m, s, rad.
duration: 10.0
time_step: 0.001
control_period: 0.001
sphere:
  center: [0.7, 0.0, 0.5]
  radius: 0.3
start: {direction: [-1, 1, 1]}
goal: {direction: [-1, -1, 1]}
obstacles:
  - center: {direction: [-1, 0, 1.1]}
    radius: 0.05
# The paper's own DS: the geodesic potential k d^2 / 2 and the obstacle metric
# with y in metres (length_scale 1; the library's defaults are the smooth
# chordal potential and a barrier in units of the sphere's radius).
tasks:
  attractor: {stiffness: 10.0, damping: 0.0, weight: 1.0, potential: geodesic}
  sphere_damping: {damping: 5.0, weight: 1.0}
  obstacle: {a: 1.0, b: 3.0, weight: 1.0, length_scale: 1.0}
