"""Model vs measurements: standardized residuals, figure of merit, plots and a report."""

from .core import CONDITION_COLUMNS, compare, summarize, standardized_residual

__all__ = ["CONDITION_COLUMNS", "compare", "summarize", "standardized_residual"]
