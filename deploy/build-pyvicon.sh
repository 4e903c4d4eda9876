#!/usr/bin/env bash
# Build and install pyvicon-datastream (the Vicon DataStream SDK's Python wrapper, the optional
# extra behind `--pose-source vicon:`) against Debian's Boost. Its own build downloads Boost from
# GitHub at build time; this takes the sdist from PyPI, points its CMake at the system Boost
# instead, lets its blocking GetFrame release the GIL, and installs it into the running Python
# (or PYTHON). A build already installed is kept unless it lacks the GIL fix (FORCE=1 rebuilds).
# Usage: deploy/build-pyvicon.sh   (as root for the apt step, or with the Boost -dev packages in place)
set -euo pipefail
PY=${PYTHON:-python3}
VERSION=0.2.4
MARK="$("$PY" -c "import pyvicon_datastream, pathlib; print(pathlib.Path(pyvicon_datastream.__file__).parent / 'FLYNERF_BUILD')" 2>/dev/null || true)"
if [ "${FORCE:-0}" = 1 ] || [ -z "$MARK" ] || [ ! -f "$MARK" ]; then
    if [ ! -e /usr/include/boost/asio.hpp ] || ! ls /usr/lib/*/libboost_thread.so >/dev/null 2>&1; then
        apt-get install -y -q libboost-system-dev libboost-thread-dev libboost-filesystem-dev >/dev/null \
            || { apt-get update -q >/dev/null && apt-get install -y -q libboost-system-dev libboost-thread-dev libboost-filesystem-dev >/dev/null; }
    fi
    WORK=$(mktemp -d)
    trap 'rm -rf "$WORK"' EXIT
    "$PY" -m pip download --quiet --no-deps --no-binary pyvicon-datastream "pyvicon-datastream==$VERSION" -d "$WORK"
    tar -xzf "$WORK/pyvicon_datastream-$VERSION.tar.gz" -C "$WORK"
    SRC="$WORK/pyvicon_datastream-$VERSION"
    "$PY" - "$SRC/CMakeLists.txt" <<'PYEOF'
import re, sys
path = sys.argv[1]
s = open(path).read()
# the FetchContent block that downloads Boost -> the system's Boost
s, n = re.subn(r"# Add Boost Lib Sources.*?FetchContent_MakeAvailable\(Boost\)",
               "find_package(Boost REQUIRED COMPONENTS system thread filesystem)", s, flags=re.S)
assert n == 1, "pyvicon-datastream's CMakeLists.txt changed: the Boost download block was not found"
s = re.sub(r"# Boost Header Libraries\ntarget_include_directories\(ViconDataStreamSDK_CPP PRIVATE.*?\n\)\n",
           "target_include_directories(ViconDataStreamSDK_CPP PRIVATE ${Boost_INCLUDE_DIRS})\n", s, flags=re.S)
open(path, "w").write(s)
# GetFrame blocks (up to 1 s) waiting for the next frame, holding the GIL: the whole process
# (the agent's event loop) would stall with it. Release the GIL around it, as Connect does.
wrapper = path.replace("CMakeLists.txt", "pyvicon_datastream/pyvicon_datastream_wrapper.cpp")
w = open(wrapper).read()
old = "        out = client->GetFrame();\n"
assert w.count(old) == 1, "pyvicon-datastream's wrapper changed: GetFrame call not found"
w = w.replace(old, "        Py_BEGIN_ALLOW_THREADS\n        out = client->GetFrame();\n        Py_END_ALLOW_THREADS\n")
open(wrapper, "w").write(w)
PYEOF
    CMAKE_BUILD_PARALLEL_LEVEL=$(nproc) "$PY" -m pip install --quiet --force-reinstall --no-deps "$SRC"
    "$PY" -c "import pyvicon_datastream, pathlib; (pathlib.Path(pyvicon_datastream.__file__).parent / 'FLYNERF_BUILD').write_text('system Boost, GetFrame releases the GIL\n')"
fi
"$PY" -c "import pyvicon_datastream as pv; print('pyvicon_datastream', pv.__file__)"
