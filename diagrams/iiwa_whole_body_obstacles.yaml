# The iiwa14 reaches an R^3 goal with its tool point through five static
# balls placed across the sweep of its elbow, forearm and wrist: the whole
# arm (its 12 collision spheres) bends around them, not only the tool.
# The QP's hard clearance rows keep every body >= d_min from every ball.
# Units: m, s, rad. README: "Whole-body avoidance".
duration: 6.0
robot:
  model_url: package://drake_models/iiwa_description/urdf/iiwa14_spheres_collision.urdf
  base_frame: base
  tool_frame: iiwa_link_7
initial:
  q: [-0.8, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0]
tree:
  nodes:
    - {name: ee, parent: q, manifold: !Euclidean {dim: 3}, map: !BodyPoint {}}
  tasks:
    - !EuclideanAttractor {name: reach, node: ee, goal: [0.45, 0.3, 0.45], stiffness: 10.0,
                       damping: 6.0, potential: soft_norm, length_scale: 0.15}
    - !WholeBodyObstacles
      name: balls
      node: q
      balls:
        - {center: [0.10, -0.06, 0.90], radius: 0.05}   # over the elbow
        - {center: [0.26, -0.10, 0.84], radius: 0.05}   # over the forearm
        - {center: [0.30, -0.05, 0.55], radius: 0.05}   # under the forearm
        - {center: [0.47, -0.10, 0.74], radius: 0.05}   # over the wrist
        - {center: [0.56, -0.05, 0.45], radius: 0.05}   # beside the tool's line
      activation: 0.15
      a: 1.0
      b: 3.0
      weight: 1.0
      length_scale: 1.0
      clearance: {enabled: true, k1: 20.0, k2: 100.0, d_min: 0.02, max_pairs: 32}
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0}
qp:
  tracked_node: ee
