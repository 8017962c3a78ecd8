"""The layers import one way (README "Layout"): each subpackage, with every module in it,
is imported in a fresh interpreter, and the modules it pulled in must all come from the
layers below it."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

#: What each subpackage may import of the package (besides the base modules
#: ``torch_payload``, ``torch_payload.constants``, ``torch_payload._validation``,
#: ``torch_payload._native``), and which
#: heavy third-party packages it must not pull in.
ALLOWED: dict[str, tuple[set[str], set[str]]] = {
    "rigid_body": (set(), {"mujoco", "lightning", "gpytorch"}),
    "signal": (set(), {"mujoco", "lightning", "gpytorch"}),
    "description": (set(), {"mujoco", "lightning", "gpytorch", "pytorch_kinematics"}),
    # pytorch-kinematics imports mujoco itself (for its MJCF reader): no check of it there
    "kinematics": ({"rigid_body", "description"}, {"lightning", "gpytorch"}),
    "datasets": ({"rigid_body", "description", "signal"}, {"mujoco", "lightning", "gpytorch"}),
    "sim": ({"rigid_body", "description", "kinematics", "datasets", "signal"},
            {"lightning", "gpytorch"}),
    "models": ({"rigid_body", "description", "kinematics", "datasets", "signal"},
               {"lightning"}),
    "lightning": ({"rigid_body", "description", "kinematics", "datasets", "signal", "sim",
                   "models"}, set()),
    "usecases": ({"rigid_body", "description", "kinematics", "datasets", "signal", "sim",
                  "models", "lightning"}, set()),
}
BASE = {"torch_payload", "torch_payload.constants", "torch_payload._validation",
        "torch_payload._native"}

_PROBE = """
import importlib, json, pkgutil, sys
name = sys.argv[1]
pkg = importlib.import_module(name)
for info in pkgutil.walk_packages(pkg.__path__, name + "."):
    importlib.import_module(info.name)
print(json.dumps(sorted(m for m in sys.modules)))
"""


def _imported_by(package: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", _PROBE, f"torch_payload.{package}"],
                         capture_output=True, text=True, check=True)
    return list(json.loads(out.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_a_layer_imports_only_the_layers_below(package: str) -> None:
    allowed, forbidden_third_party = ALLOWED[package]
    modules = _imported_by(package)
    ours = {m for m in modules if m.startswith("torch_payload")}
    bad = sorted(
        m for m in ours - BASE
        if m.split(".")[1] != package and m.split(".")[1] not in allowed
    )
    assert not bad, f"torch_payload.{package} imports modules of upper layers: {bad}"
    heavy = sorted({m.split(".")[0] for m in modules} & forbidden_third_party)
    assert not heavy, f"torch_payload.{package} imports {heavy}"


def test_importing_the_package_imports_nothing_heavy() -> None:
    probe = ("import json, sys, torch_payload; "
             "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
             "('torch', 'mujoco', 'lightning', 'gpytorch', 'numpy'))))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True)
    assert json.loads(out.stdout) == []


def test_the_probe_sees_an_upward_import() -> None:
    """The check above can fail: the use cases do import the layers below them."""
    ours = {m for m in _imported_by("usecases") if m.startswith("torch_payload.")}
    assert "torch_payload.usecases.identify" in ours
    assert "torch_payload.kinematics" in ours
