"""The wheel ships what the source tree holds: every module and every data file of the package
folders, under the names ``setup.py`` maps them to (a folder without ``__init__.py`` once left
the whole NeRF engine out of a non-editable install)."""

import ast
import shutil
import subprocess
import sys
import zipfile

import pytest

from .conftest import REPO


def _folders() -> dict[str, str]:
    """``setup.py``'s FOLDERS: import name -> source folder."""
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", None) == "FOLDERS":
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py has no FOLDERS mapping")


def _source_files() -> dict[str, str]:
    """Every file a package folder holds, as its path inside the wheel -> its path in the repo."""
    out = {}
    for name, folder in _folders().items():
        root = REPO / folder
        for path in root.rglob("*"):
            rel = path.relative_to(root)
            if not path.is_file() or "__pycache__" in rel.parts or path.suffix == ".pyc":
                continue
            out["/".join([*name.split("."), *rel.parts])] = str(path.relative_to(REPO))
    return out


def test_every_folder_with_modules_is_a_package():
    missing = []
    for folder in _folders().values():
        for d in [REPO / folder, *(p for p in (REPO / folder).rglob("*") if p.is_dir())]:
            if "__pycache__" not in d.parts and any(d.glob("*.py")) and not (d / "__init__.py").is_file():
                missing.append(str(d.relative_to(REPO)))
    assert not missing, f"folders with modules but no __init__.py (a wheel leaves them out): {missing}"


@pytest.mark.timeout(240)
def test_the_wheel_holds_every_source_file(tmp_path):
    # built from a copy: setuptools' build/ folder in the tree would keep modules since deleted
    src = tmp_path / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".git", "build", "*.egg-info", "__pycache__", ".venv",
                                                             "demo-out", ".pytest_cache"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                        "-w", str(tmp_path), str(src)], capture_output=True, text=True, timeout=220)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    wheel = next(tmp_path.glob("flynerf-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = _source_files()
    missing = sorted(src for inside, src in expected.items() if inside not in names)
    assert not missing, f"source files the wheel leaves out: {missing}"
    # the evaluator a fresh install scores with, and the NeRF engine, are there
    for must in ("flynerf/ground/evaluator/models/evaluator.onnx", "flynerf/ground/evaluator/models/paper/evaluator.onnx",
                 "flynerf/ground/nerf/__init__.py",
                 "flynerf/ground/nerf/trainer.py"):
        assert must in names
    shipped = {n for n in names if n.startswith("flynerf/") and not n.endswith("/")}
    extra = sorted(shipped - set(expected))
    assert not extra, f"files in the wheel that the source tree does not hold: {extra}"
