"""Find the missing physics: rank candidate effects by how much each would lower the misfit of the
current model (a score test on simulated sensitivities), refit the best, check it on held-out data."""

from .loop import candidate_names, diagnose, verdict
from .score import candidate_scores, held_out_check, sensitivity_rows

__all__ = ["candidate_names", "candidate_scores", "diagnose", "held_out_check", "sensitivity_rows", "verdict"]
