"""The code layout's promises: the pure model imports no framework, library code reads no other
module's private names (nor NumPy's), modules stay readable, and one core sits under the views."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
LIBRARY = sorted(p for d in ("hmrc_env", "agents", "train", "examples") for p in (ROOT / d).rglob("*.py"))
#: Private names of libraries outside HMRC that the code reads on purpose, each for a reason given
#: where it is used (a workaround of the library's own behaviour).
FOREIGN = {"os._exit", "multiprocessing.util._exit_function", "h._asdict", "m._last_obs", "policy._predict"}


def test_the_pure_model_imports_no_framework():
    code = "import sys, hmrc_env.model, hmrc_env.optimum; print(sorted({'pettingzoo', 'gymnasium'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]"


def test_the_env_ids_register_in_either_import_order():
    for first, second in (("hmrc_env", "gymnasium, pettingzoo"), ("gymnasium, pettingzoo", "hmrc_env")):
        code = (
            f"import {first}\nimport {second}\nimport gymnasium, pettingzoo\n"
            "print(type(gymnasium.make('hmrc/HMRC-v0').unwrapped).__name__, "
            "type(pettingzoo.make('parallel', 'hmrc/hmrc-v0')).__name__)"
        )
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
        assert out.stdout.split() == ["HMRCJointEnv", "HMRCParallelEnv"], (first, out.stderr)


def _own_privates(tree: ast.Module) -> set[str]:
    """The private names the module itself defines: its functions, classes, methods and the
    attributes its code assigns (``self._x = ...``): reading those anywhere in the module is allowed."""
    own = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            own.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            own.add(node.attr)
    return {n for n in own if re.match(r"_[^_]", n)}


def _private_reads(path: Path) -> list[str]:
    """Reads of private names the module does not define: ``obj._name`` (not ``self._name``: a
    subclass may use its bases' protected members) and ``from m import _name``."""
    tree = ast.parse(path.read_text())
    own = _own_privates(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            found += [f"from {node.module} import {a.name}" for a in node.names if re.match(r"_[^_]", a.name)]
        elif isinstance(node, ast.Attribute) and re.match(r"_[^_]", node.attr) and node.attr not in own:
            owner = ast.unparse(node.value)
            # a class's own (or its bases') members, the protected interface of a subclass
            if owner not in ("self", "cls", "super()") and f"{owner}.{node.attr}" not in FOREIGN:
                found.append(f"{owner}.{node.attr}")
    return found


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: str(p.relative_to(ROOT)))
def test_library_code_reads_no_private_names_of_other_modules(path):
    assert _private_reads(path) == []


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: str(p.relative_to(ROOT)))
def test_modules_over_500_lines_say_why(path):
    lines = path.read_text().count("\n")
    if lines > 500:
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        assert "lines" in doc, f"{path.name} has {lines} lines and no reason in its docstring"


def test_one_step_method_per_public_view():
    """``def step(`` in hmrc_env/: the simulator's, and one per public view (the batched core advances)."""
    found = sorted(
        str(p.relative_to(ROOT))
        for p in (ROOT / "hmrc_env").rglob("*.py")
        for _ in re.finditer(r"def step\(", p.read_text())
    )
    assert found == [
        "hmrc_env/gym_env.py",
        "hmrc_env/integrations/gym_vector.py",
        "hmrc_env/parallel.py",
        "hmrc_env/sim.py",
    ]
