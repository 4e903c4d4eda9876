"""The drone side must stay light: no torch, no onnxruntime, nothing from flynerf.ground."""

import subprocess
import sys

CHECK = r"""
import pkgutil, sys, importlib
import flynerf.onboard
for m in pkgutil.walk_packages(flynerf.onboard.__path__, "flynerf.onboard."):
    importlib.import_module(m.name)
from flynerf.cli import main
rc = main(["onboard", "stream", "--store", sys.argv[1], "--frames", "2", "--rate", "0",
           "--linger", "0", "--listen", "tcp/127.0.0.1:0", "--no-multicast-scouting"])
assert rc == 0, rc
heavy = sorted(n for n in sys.modules if n.split(".")[0] in ("torch", "onnxruntime", "onnx", "skimage")
               or n.startswith("flynerf.ground"))
print("HEAVY", heavy)
"""


def test_onboard_never_imports_heavy_modules(tmp_path):
    out = subprocess.run([sys.executable, "-c", CHECK, str(tmp_path / "store")], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "HEAVY []" in out.stdout, out.stdout
