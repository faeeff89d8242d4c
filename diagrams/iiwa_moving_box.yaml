# A box slides across the table (a world model moved kinematically: its
# directive frame follows a !Linear path through the controller's
# task_parameters input, as the balls do) through the space where the
# iiwa14 holds its tool; the arm gives way and comes back once it has
# passed. Units: m, s, rad. README: "Your cell".
duration: 8.0
robot:
  model_url: package://drake_models/iiwa_description/urdf/iiwa14_spheres_collision.urdf
  base_frame: base
  tool_frame: iiwa_link_7
directives:
- add_model: {name: table, file: "package://drake_models/manipulation_station/table_wide.sdf"}
- add_weld: {parent: world, child: table::table_body, X_PC: {translation: [0.55, 0.0, 0.0]}}
- add_frame: {name: box_origin, X_PF: {base_frame: world, translation: [0.55, -0.6, 0.30]}}
- add_model: {name: box, file: "package://drake_pbds/sliding_box.sdf"}
- add_weld: {parent: box_origin, child: box::box}
initial:
  q: [0.0, 0.6, 0.0, -1.4, 0.0, 1.0, 0.0]
tree:
  nodes:
    - {name: ee, parent: q, manifold: !Euclidean {dim: 3}, map: !BodyPoint {}}
  tasks:
    - !EuclideanAttractor {name: hold, node: ee, goal: [0.55, 0.0, 0.35], stiffness: 10.0,
                           damping: 6.0, potential: soft_norm, length_scale: 0.15}
    - !WholeBodyObstacles
      name: cell
      node: q
      activation: 0.15
      moving:
        - {frame: box_origin, path: !Linear {to: [0.55, 0.6, 0.30], speed: 0.2, start_time: 0.5}}
      clearance: {enabled: true, k1: 20.0, k2: 100.0, d_min: 0.02, max_pairs: 32}
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0}
qp:
  tracked_node: ee
