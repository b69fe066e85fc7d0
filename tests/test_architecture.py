"""The code's structure, checked: who may import whom, where PyBullet is called, private
attributes, file lengths, citations, and the README's generated observation table."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from aerial_recovery_env.observation import PRIVILEGED_LAYOUT
from aerial_recovery_env.sensors import STATE_LAYOUT

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("aerial_recovery_env", "baselines", "agents", "train")
"""In dependency order: each may import only those before it."""

LONG_FILES: dict[str, str] = {
    "aerial_recovery_env/quadrotor.py":
        "the child's whole dynamics in one module (mixer, rate loop, rate gyro, motors and "
        "the force model): the one place the simulation and the tests compute it from",
    "baselines/qp.py":
        "the MPC generator's compiled kernels, which call one another: Numba's cache notices "
        "a change only in a kernel's own file (numba/numba#8396 is unmerged), so a kernel "
        "split from its callees could run stale compiled code after an upgrade",
    "aerial_recovery_env/sim.py":
        "the one module that calls PyBullet (test_pybullet_is_called_only_in_sim): the "
        "world's bodies, its state, contacts, capture and rendering all go through it",
    "aerial_recovery_env/env.py":
        "the environment's step in one class, in its order (the batched step, batch_step.py, "
        "follows that order operation by operation, so the two are read side by side)",
    "baselines/reference.py":
        "the pipeline's step in one method, in its order (the compiled end of it, "
        "command.py, follows that order operation by operation, so the two are read side "
        "by side)",
}
"""Files allowed over MAX_LINES, and why."""
MAX_LINES = 400


def _sources(*roots: str) -> list[Path]:
    return sorted(p for r in roots for p in (ROOT / r).rglob("*.py"))


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("index,package", list(enumerate(PACKAGES)))
def test_dependencies_point_one_way(index, package):
    later = set(PACKAGES[index + 1:])
    bad = {str(p.relative_to(ROOT)): sorted(_imports(p) & later) for p in _sources(package)}
    assert not {k: v for k, v in bad.items() if v}


def test_pybullet_is_called_only_in_sim():
    users = [str(p.relative_to(ROOT)) for p in _sources(*PACKAGES, "benchmarks")
             if "pybullet" in _imports(p)]
    assert users == ["aerial_recovery_env/sim.py"]


NUMBA_INTERNALS: dict[str, str] = {
    "aerial_recovery_env/kernel_cache.py":
        "Numba's cache locators and its source hash, to give a kernel a cache stamp over its "
        "callees' files (numba/numba#8396); it checks they exist and falls back if not",
    "aerial_recovery_env/numerics.py":
        "a Numba intrinsic's struct proxy (``_getvalue``, the extension API's own spelling)",
    "tests/test_batch.py": "the cache locator a cached kernel got, to test its stamp",
}
"""Files that read Numba's own underscored names, and why (none reads this project's)."""


def test_no_private_attribute_of_another_object_is_read_outside_its_module():
    """``x._name`` with ``x`` not ``self``/``cls`` (private state of someone else)."""
    hits = []
    for p in _sources(*PACKAGES, "benchmarks", "tests"):
        if str(p.relative_to(ROOT)) in NUMBA_INTERNALS:
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                    and not node.attr.startswith("__")
                    and not (isinstance(node.value, ast.Name)
                             and node.value.id in ("self", "cls"))):
                hits.append(f"{p.relative_to(ROOT)}:{node.lineno} {ast.unparse(node)}")
    assert not hits


def test_files_stay_short_or_say_why():
    long = {str(p.relative_to(ROOT)): len(p.read_text().splitlines())
            for p in _sources(*PACKAGES, "benchmarks", "tests")}
    over = {k: n for k, n in long.items() if n > MAX_LINES and k not in LONG_FILES}
    assert not over, f"over {MAX_LINES} lines without a reason in LONG_FILES: {over}"


def test_code_cites_only_documents_in_the_repository():
    cited = []
    for p in _sources(*PACKAGES, "benchmarks", "tests"):
        if re.search(r"\bSPEC\b", p.read_text()):
            cited.append(str(p.relative_to(ROOT)))
    assert not cited
    assert (ROOT / "docs" / "design.md").is_file()


def _readme_table(after: str) -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index(after)
    block = text[start:].split("\n\n")[1]
    return block.strip()


def test_ruff_is_clean():
    import subprocess
    import sys

    pytest.importorskip("ruff")
    out = subprocess.run([sys.executable, "-m", "ruff", "check", str(ROOT)],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout[-3000:]


def test_readme_observation_tables_are_the_layouts():
    """The README's tables are generated (``python -m aerial_recovery_env.observation``);
    this fails when a field changes and the README was not regenerated."""
    assert _readme_table("<!-- state-table -->") == STATE_LAYOUT.table()
    assert _readme_table("<!-- privileged-table -->") == PRIVILEGED_LAYOUT.table()
