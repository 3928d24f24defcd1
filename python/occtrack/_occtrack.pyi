"""Type stubs of the extension module (docs in occtrack/__init__.py and docs/MODEL.md)."""

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

class SettingsError(ValueError):
    """A scenario setting is invalid; ``field`` names it (None for a parse error)."""

    field: Optional[str]

class Scenario:
    """A validated scenario: every setting of docs/MODEL.md, defaults where not given."""

    def __init__(self) -> None: ...
    @staticmethod
    def from_toml(text: str) -> "Scenario": ...
    @staticmethod
    def from_file(path: Union[str, PathLike[str]]) -> "Scenario": ...
    @staticmethod
    def from_dict(settings: Dict[str, Any]) -> "Scenario": ...
    def with_setting(self, key: str, value: Union[str, int, float, bool]) -> "Scenario": ...
    def to_toml(self) -> str: ...
    def to_dict(self) -> Dict[str, Any]: ...

def run_episode(
    scenario: Scenario,
    planner: str = "robust",
    seed: Optional[int] = None,
    steps: Optional[int] = None,
    timing: bool = True,
) -> Dict[str, Any]:
    """One closed-loop episode. Keys: time, error, target_trace, nees, measurements, lost (K,);
    target, estimate (K, 2); quadrotors, quadrotor_estimates, controls (K, n, 3); summary;
    episode_seconds (the Rust episode's wall time, without the conversion to Python)."""

def plan(scenario: Scenario, request: Dict[str, Any], planner: str = "robust", seed: int = 0) -> Dict[str, Any]:
    """One plan from a belief: the request and the response of ``occtrack plan`` (README "One plan")."""

def visibility(scenario: Scenario, quadrotors: Sequence[Sequence[float]], target: Sequence[float]) -> Dict[str, Any]: ...

def sweep(
    scenario: Scenario,
    out: Union[str, PathLike[str]],
    settings: Optional[Sequence[Tuple[str, Sequence[Any]]]] = None,
    planners: Optional[Sequence[str]] = None,
    runs: int = 10,
    shard: Optional[Tuple[int, int]] = None,
    timing: bool = False,
    jobs: int = 0,
) -> Dict[str, Any]: ...

def merge(dirs: Sequence[Union[str, PathLike[str]]], out: Union[str, PathLike[str]]) -> Dict[str, Any]: ...
