"""Global and local maximisers over a box: stochastic branch-and-bound and Nelder-Mead."""

from .bnb import BranchAndBoundResult, Evaluation, stochastic_branch_and_bound
from .refine import RefineResult, nelder_mead_refine

__all__ = [
    "BranchAndBoundResult",
    "Evaluation",
    "RefineResult",
    "nelder_mead_refine",
    "stochastic_branch_and_bound",
]
