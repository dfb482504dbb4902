"""User studies: the PTPE pilot study that calibrates Eq. 11 (§4.2, Figure 6) and the method
comparison of §5.3 (Likert and 2AFC, Figures 9-10). See docs/study.md."""
from .fit import cell_means, contour, fit_exponential, fit_ptpe, read_responses, synthetic_rows
from .present import Presenter, ResponseLog, ScriptedPresenter, WindowPresenter, play, rate_stats
from .ptpe_study import PTPE_COLUMNS, PTPEStudy, grid, pacing_schedule, trial_order

__all__ = ["cell_means", "contour", "fit_exponential", "fit_ptpe", "read_responses", "synthetic_rows", "Presenter",
           "ResponseLog", "ScriptedPresenter", "WindowPresenter", "play", "rate_stats", "PTPE_COLUMNS", "PTPEStudy",
           "grid", "pacing_schedule", "trial_order"]
