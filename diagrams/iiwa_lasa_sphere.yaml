# A learned motion on the paper's sphere: the LASA S shape (the model of
# diagrams/iiwa_lasa_board.yaml, learned by
#   drake-pbds learn Sshape --out diagrams/models/lasa_sshape.json)
# drawn in the log chart of the sphere at a goal on its top, robot side (the
# point [0.569, 0.066, 0.762]): the leaf's map
# !SphereLogChart takes the tool point's radial projection to the tangent
# plane at the goal (m along the surface), where the field is certified; the
# surface task holds the tool on the sphere and the tool axis points at its
# centre (paper Sec. 4). Units: m, s, rad. README: "Learned motions".
duration: 7.0
initial:
  # the first demonstration's start, on the sphere: the chart's exp map of size * z0
  tool_position: [0.544, 0.2068, 0.6513]
  tool_axis: [0.5201, -0.6893, -0.5044]
tree:
  nodes:
    - {name: ee, parent: q, manifold: !Euclidean {dim: 3}, map: !BodyPoint {}}
  tasks:
    - !LearnedDs
      name: draw
      node: ee
      model: models/lasa_sshape.json
      map: !SphereLogChart {center: [0.7, 0.0, 0.5], radius: 0.3, attractor: [-1, 0.5, 2]}
      origin: [0, 0]
      size: 0.2                        # m (along the surface) per model unit
    - !SpringDamper
      name: surface
      node: ee
      map: !SphereSurfaceDistance {center: [0.7, 0.0, 0.5], radius: 0.3}
      stiffness: 400.0
      damping: 40.0
      weight: 100.0
    - !SpringDamper
      name: tool_axis
      node: q
      map: !ToolAxisAlignment {center: [0.7, 0.0, 0.5]}
      stiffness: 100.0
      damping: 20.0
      weight: 1.0
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0}
qp:
  tracked_node: ee
