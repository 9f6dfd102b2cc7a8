"""The grasp optimiser: where on the needle to grasp, and how, from a teleoperation prior.

Module map (one concept each):
- `params`: the grasp's parameters on the needle (arc position, approach angle, flip) and the needle's
  geometry; the grasp and pre-grasp poses they imply.
- `prior`: the Gaussian prior over grasp parameters, fitted from demonstrations.
- `demos`: reading, writing and recording teleoperated demonstrations.
- `problem`: the CasADi grasp problem (cost terms, bounds) shared by the NLP and the fallbacks.
- `nlp`: the warm-started IPOPT solve of that problem.
- `fallback`: a grid of candidates solved by analytic and damped-least-squares IK, when the NLP fails.
- `plan`: `GraspPlanner`, which runs the NLP and the fallbacks and returns a typed `GraspPlan`.
- `config`: the planner's configuration (`configs/grasp.yaml`).
- `errors`: `GraspUnreachable`, `DemonstrationError`.
- `scenarios`: random reachable needle poses for tests and the bench.
"""

from planner.grasp.config import GraspPlannerConfig, load_grasp_config
from planner.grasp.demos import Demonstration, read_demonstrations
from planner.grasp.errors import DemonstrationError, GraspUnreachable
from planner.grasp.fallback import GraspQuery
from planner.grasp.params import GraspParams, NeedleGeometry, T_rc_grasp, T_rc_pregrasp
from planner.grasp.plan import GraspCosts, GraspPlan, GraspPlanner, PlanSolver, PlanStatus
from planner.grasp.prior import GraspPrior, fit_prior

__all__ = [
    "Demonstration",
    "DemonstrationError",
    "GraspCosts",
    "GraspParams",
    "GraspPlan",
    "GraspPlanner",
    "GraspPlannerConfig",
    "GraspPrior",
    "GraspQuery",
    "GraspUnreachable",
    "NeedleGeometry",
    "PlanSolver",
    "PlanStatus",
    "T_rc_grasp",
    "T_rc_pregrasp",
    "fit_prior",
    "load_grasp_config",
    "read_demonstrations",
]
