"""The scripts of ``benchmarks/`` imported as modules, for their tests."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def load_benchmark(name: str, prefix: str = "test_") -> ModuleType:
    """``benchmarks/NAME.py`` as module ``PREFIX + NAME``, registered in ``sys.modules`` (its dataclasses
    look their module up there)."""
    spec = importlib.util.spec_from_file_location(f"{prefix}{name}", BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod
