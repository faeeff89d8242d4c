# A fast ball meets an arm already at its velocity limit. The iiwa14 swings
# towards its goal with the QP's velocity limits cut to 16 % of the model's
# (qp.velocity_scale), so that its joints run at their velocity bounds, and a
# 0.1 m ball comes head-on at 0.5 m/s along the line through the goal. The
# arm must give way while the joints that would move it away are at their
# bounds: the clearance rows keep every body >= d_min with the velocity
# limits held, and metrics.json's whole_body.relaxed says whether they had
# to give (qp.velocity_scale 0.12: they must, the arm cannot outrun it).
# Units: m, s, rad. docs/validation.md: "Clearance under saturation".
duration: 2.9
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
    - !EuclideanAttractor {name: reach, node: ee, goal: [0.45, 0.3, 0.45], stiffness: 20.0,
                       damping: 8.0, potential: soft_norm, length_scale: 0.15}
    - !WholeBodyObstacles
      name: balls
      node: q
      balls:
        - center: [0.45, 1.2, 0.45]
          radius: 0.1
          path: !Linear {to: [0.45, -1.5, 0.45], speed: 0.5, start_time: 0.5}
      activation: 0.15
      clearance: {enabled: true, k1: 20.0, k2: 100.0, d_min: 0.02, max_pairs: 32}
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0}
qp:
  tracked_node: ee
  velocity_scale: 0.16
