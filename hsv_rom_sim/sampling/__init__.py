"""Sampling: LHS of the state/input box, complex-step Jacobians, chunked resumable store."""
from .complex_step import central_difference_jacobians, complex_step_jacobians, jacobians
from .config import SamplingConfig, load_sampling_config
from .executors import LocalExecutor, SerialExecutor, make_executor
from .lhs import batch_seed, latin_hypercube, unit_latin_hypercube
from .runner import FailedPoint, SampleSet, evaluate_chunk, evaluate_points, sample
from .store import SampleStore, StoreMismatchError

__all__ = ["central_difference_jacobians", "complex_step_jacobians", "jacobians", "SamplingConfig",
           "load_sampling_config", "LocalExecutor", "SerialExecutor", "make_executor", "batch_seed",
           "latin_hypercube", "unit_latin_hypercube", "FailedPoint", "SampleSet", "evaluate_chunk",
           "evaluate_points", "sample", "SampleStore", "StoreMismatchError"]
