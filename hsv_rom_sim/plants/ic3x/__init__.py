"""IC3X-like flexible hypersonic reference plant (paper section III.C; docs/plant-model.md)."""
from .plant import BOX_USER_UNITS, DEFAULT_ALTITUDE_M, DEFAULT_MESH_LEVEL, DEFAULT_SPEED_MPS, IC3XPlant
from .trim import ManeuverResult, TrimResult, fin_schedule, pitch_maneuver, solve_trim, trim

__all__ = ["IC3XPlant", "TrimResult", "ManeuverResult", "solve_trim", "trim", "pitch_maneuver",
           "fin_schedule", "BOX_USER_UNITS", "DEFAULT_ALTITUDE_M", "DEFAULT_MESH_LEVEL",
           "DEFAULT_SPEED_MPS"]
