# The base of `drake-pbds campaign`: the paper's robot, sphere and limits with
# the library's default tasks (the chordal attractor, the barrier in units of
# the sphere's radius). Every run replaces the start, the goal and the
# obstacles with its own draw. Units: m, s, rad.
duration: 10.0
sphere:
  center: [0.7, 0.0, 0.5]
  radius: 0.3
start: {direction: [-1, 1, 1]}
goal: {direction: [-1, -1, 1]}
