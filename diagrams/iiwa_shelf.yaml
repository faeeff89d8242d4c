# The iiwa14 in a cell placed by Drake's model directives: a table and the
# manipulation station's shelves on it, opening towards the robot. The
# tool point goes from above the table into the shelves' middle
# compartment, out again, and into the top one. The whole arm (its 12
# collision spheres) avoids the boards and walls (box collision geometry,
# world pairs from one SceneGraph query per step); the QP's hard clearance
# rows keep every pair >= d_min. Off run: scripts/cell_off_runs.py --off world.
# Units: m, s, rad. README: "Your cell".
duration: 10.0
robot:
  model_url: package://drake_models/iiwa_description/urdf/iiwa14_spheres_collision.urdf
  base_frame: base
  tool_frame: iiwa_link_7
directives:
- add_model: {name: table, file: "package://drake_models/manipulation_station/table_wide.sdf"}
- add_weld: {parent: world, child: table::table_body, X_PC: {translation: [0.55, 0.0, 0.0]}}
- add_model: {name: shelves, file: "package://drake_models/manipulation_station/shelves.sdf"}
- add_weld:
    parent: world
    child: shelves::shelves_body
    X_PC: {translation: [0.80, 0.0, 0.4075], rotation: !Rpy {deg: [0.0, 0.0, 180.0]}}
initial:
  q: [0.0, 0.2, 0.0, -1.5, 0.0, 1.2, 0.0]
tree:
  nodes:
    - {name: ee, parent: q, manifold: !Euclidean {dim: 3}, map: !BodyPoint {}}
  tasks:
    - !EuclideanAttractor
      name: reach
      node: ee
      goal: [0.80, 0.0, 0.41]            # the middle compartment
      stiffness: 10.0
      damping: 6.0
      potential: soft_norm
      length_scale: 0.15
      waypoints:
        - {time: 4.0, goal: [0.50, 0.0, 0.60]}   # out in front of the shelves
        - {time: 6.0, goal: [0.80, 0.0, 0.67]}   # the top compartment
    - !WholeBodyObstacles
      name: cell
      node: q
      activation: 0.15
      clearance: {enabled: true, k1: 20.0, k2: 100.0, d_min: 0.02, max_pairs: 32}
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0}
qp:
  tracked_node: ee
