# The iiwa14's tool point held on a table plane (z = 0.3 m) moves between
# two points on it, around a planar obstacle: a ball centred on the plane,
# whose cut by the plane is a disc of radius 0.06 m. The tool axis is held
# normal to the table (pointing down) by an attractor on the axis's S^2.
# Units: m, s, rad. README: "Task trees" documents every map and task.
duration: 8.0
initial:
  tool_position: [0.55, -0.25, 0.3]
  tool_axis: [0, 0, -1]
tree:
  nodes:
    - {name: ee, parent: q, manifold: !Euclidean {dim: 3}, map: !BodyPoint {}}
    - name: axis
      parent: q
      manifold: !Sphere {center: [0, 0, 0], radius: 1.0}
      map: !BodyAxis {axis: [0, 0, 1]}   # the tool z-axis, a unit vector
  tasks:
    - !EuclideanAttractor {name: reach, node: ee, goal: [0.55, 0.25, 0.3], stiffness: 10.0,
                       damping: 6.0, potential: soft_norm, length_scale: 0.1}
    - !SpringDamper
      name: table
      node: ee
      map: !PlaneDistance {normal: [0, 0, 1], point: [0, 0, 0.3]}
      stiffness: 400.0
      damping: 40.0
      weight: 100.0
    - !BallObstacles
      name: disc
      node: ee
      balls: [{center: [0.56, 0.0, 0.3], radius: 0.06}]
      a: 0.2
      b: 3.0
      length_scale: 0.1
    - !SphereAttractor {name: tool_down, node: axis, goal: {direction: [0, 0, -1]},
                        stiffness: 100.0, damping: 20.0, weight: 1.0, potential: chordal}
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0}
qp:
  tracked_node: ee
