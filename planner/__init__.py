"""planner: the PSM's kinematics, IK, trajectories and grasp choice; the base of the import graph.

Module map (one concept each):

- `psm_params`: `PSMParams`, the frozen value objects read from ``configs/psm_lnd400006.yaml``, the single
  source of truth for the PSM (docs/psm.md); `mdh`: the one modified-DH link formula every model uses;
- `kinematics`: `PSM`, numpy forward kinematics ``T_rc_tip`` and the geometric Jacobian, limit checks;
- `casadi_fk`, `pinocchio_model`: the same chain as CasADi symbols (MPC, grasp NLP) and as a Pinocchio
  model (DLS IK, safety filter);
- `ik`: closed-form `analytic_ik` and damped-least-squares `dls_ik`, both under the joint and RCM rules;
- `trajectory`: jerk-limited Ruckig joint trajectories through waypoints, sampled at the control rate;
- `grasp` (subpackage): the grasp optimiser, `GraspPlanner` -> `GraspPlan` (its own module map);
- `frames`: the project's one SE(3) module (docs/frames.md), pure maths shared by every package;
- `errors`, `checks`: `NeedlePickupError`, the root of every error in the project, with the planner's
  own errors; input checks that raise them;
- `schema`: the one config-schema library (pydantic) every package's YAML is read through, with the YAML
  reader and its ``base:`` inheritance.

It imports no other project package and never the simulator (docs/architecture.md).
"""
