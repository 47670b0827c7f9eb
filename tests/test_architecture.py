"""The package's layers hold and each third-party package stays in its one home (the
import-linter contracts in pyproject.toml), and the registry, not a list, knows the
built-in models."""

import ast
import pathlib
import shutil
import subprocess
import sys

import cinfer_jax

PACKAGE = pathlib.Path(cinfer_jax.__file__).parent
ROOT = PACKAGE.parent


def test_the_import_contracts_are_kept():
    """The layers, and the forbidden contracts: no hydra in the library, matplotlib only in
    plotting, jaxopt/optax only in the solvers."""
    exe = shutil.which("lint-imports") or str(pathlib.Path(sys.executable).parent / "lint-imports")
    run = subprocess.run([exe, str(ROOT / "pyproject.toml")], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert "4 kept, 0 broken" in run.stdout


def test_the_library_imports_its_own_modules_at_module_level():
    """A function-level import of cinfer_jax hides a dependency from the contract (and
    usually an import circle); optional third-party packages may stay lazy."""
    hidden = []
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text())
        top = {id(node) for node in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in top:
                names = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                if any(n == "cinfer_jax" or n.startswith("cinfer_jax.") for n in names):
                    hidden.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not hidden, hidden
