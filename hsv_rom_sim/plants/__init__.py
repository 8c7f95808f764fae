"""Plants: the Plant protocol and the built-in models (spring-mass chain, IC3X-like vehicle)."""
from .base import Plant, PlantShapeError, SampleBox, Variable, load_plant
from .chain import SpringMassChain

__all__ = ["Plant", "PlantShapeError", "SampleBox", "Variable", "load_plant", "SpringMassChain"]
