"""Causal strategies against the optimum: the forward simulator, the shipped strategies
(ECMS, adaptive ECMS, rule-based, recorded trajectories, the predictive receding-horizon DP) and the SoC-corrected comparison."""

from .compare import compare, soc_corrected_g_per_km, soc_correction_factor
from .predictive import PREVIEWS, Predictive
from .simulator import Command, Simulator, StepView, Strategy, simulate
from .strategies import ECMS, Recorded, RuleBased, candidates, tune_ecms

__all__ = ["Command", "ECMS", "PREVIEWS", "Predictive", "Recorded", "RuleBased", "Simulator", "StepView", "Strategy", "candidates", "compare",
           "simulate", "soc_corrected_g_per_km", "soc_correction_factor", "tune_ecms"]
