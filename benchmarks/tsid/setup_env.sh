#!/usr/bin/env bash
# Create the TSID benchmark environment (default .venv-tsid at the repository root):
# TSID 1.10.0, pinocchio 4.0.0 and example-robot-data (the Talos URDF), for
# benchmarks/bench_tsid.py.  Kept apart from the main .venv; not part of `make test`.
#
# libtsid 1.10.0 has no binary wheel on PyPI: it is built here from its sdist (C++,
# ~10 min on 2 cores) against pinocchio 4.0.0 -- the version the tsid binary wheel was
# built against -- in a clean build venv, so that no other pinocchio is on CMake's
# search path.  Then everything is installed from the pinned requirements.txt.
# Re-running is a no-op once the environment passes its smoke test.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
VENV=${TSID_VENV:-$ROOT/.venv-tsid}
PYTHON=${PYTHON:-python3}
JOBS=${CMEEL_JOBS:-2}

smoke() {
    # a RobotWrapper on a pinocchio model exercises the libtsid <-> pinocchio ABI
    "$VENV/bin/python" - "$ROOT/benchmarks" <<'PY'
import sys

sys.path.insert(0, sys.argv[1])
import pinocchio as pin
from bench_tsid import talos_paths

urdf = talos_paths()[0]  # example-robot-data's Talos
m = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
import tsid

r = tsid.RobotWrapper(m, False)
assert r.nv == m.nv == 38 and pin.__version__ == "4.0.0", pin.__version__
print("tsid environment ok: pinocchio", pin.__version__, "Talos nv", r.nv)
PY
}

if [ -x "$VENV/bin/python" ] && smoke 2>/dev/null; then
    exit 0
fi
"$PYTHON" -m venv "$VENV"
"$VENV/bin/pip" install --quiet --disable-pip-version-check "pip==26.3"  # for --build-constraint

WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
"$PYTHON" -m venv "$WORK/build-venv"
"$WORK/build-venv/bin/pip" install --quiet --disable-pip-version-check "pip==26.3"
echo "building libtsid 1.10.0 from its sdist (CMEEL_JOBS=$JOBS) ..."
CMEEL_JOBS=$JOBS CMEEL_RUN_TESTS=OFF nice -n 10 "$WORK/build-venv/bin/pip" wheel --quiet --disable-pip-version-check \
    --no-deps --no-cache-dir --build-constraint "$HERE/build-constraints.txt" "libtsid==1.10.0" -w "$WORK/wheels"
"$VENV/bin/pip" install --quiet --disable-pip-version-check --find-links "$WORK/wheels" --only-binary libtsid \
    -r "$HERE/requirements.txt"
smoke
