# The iiwa14's tool point draws a motion learned from demonstrations: the
# LASA handwriting dataset's S shape, learned by
#   drake-pbds learn Sshape --out diagrams/models/lasa_sshape.json
# (a certified LPV-DS, demonstrations 1-4), scaled to about 0.3 m on a
# vertical board in front of the robot (the plane x = 0.72 m). The page's
# x axis is the world's -y, its y axis the world's z; the S ends at
# `origin`. A ball on the page (a disc of radius 0.025 m where the board cuts
# it) lies across the learned path (its centre 2 cm off it): the pen goes
# around it. The tool axis points into the board. Units: m, s, rad.
# README: "Learned motions".
duration: 7.0
initial:
  # the first demonstration's start, placed on the page: origin + E * size * z0
  tool_position: [0.72, -0.117, 0.604]
  tool_axis: [1, 0, 0]
tree:
  nodes:
    - {name: ee, parent: q, manifold: !Euclidean {dim: 3}, map: !BodyPoint {}}
    - name: axis
      parent: q
      manifold: !Sphere {center: [0, 0, 0], radius: 1.0}
      map: !BodyAxis {axis: [0, 0, 1]}   # the tool z-axis, a unit vector
  tasks:
    - !LearnedDs
      name: draw
      node: ee
      model: models/lasa_sshape.json
      origin: [0.72, 0.11, 0.35]
      axes: [[0, -1, 0], [0, 0, 1]]    # the page's x and y axes, in the world
      size: 0.37                       # m per model unit: the S is ~0.3 m tall
    - !SpringDamper
      name: board
      node: ee
      map: !PlaneDistance {normal: [1, 0, 0], point: [0.72, 0, 0]}
      stiffness: 400.0
      damping: 40.0
      weight: 100.0
    - !BallObstacles
      name: ball
      node: ee
      balls: [{center: [0.72, -0.109, 0.358], radius: 0.025}]
      a: 0.2
      b: 3.0
      length_scale: 0.1
    - !SphereAttractor {name: tool_into_board, node: axis, goal: {direction: [1, 0, 0]},
                        stiffness: 100.0, damping: 20.0, weight: 10.0}
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0}
qp:
  tracked_node: ee
