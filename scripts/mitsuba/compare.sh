#!/usr/bin/env bash
# Renders the Mitsuba 3 scenes of scenes/mitsuba/ with Mitsuba 3 itself (pip package
# `mitsuba`, variant scalar_rgb) and with hashbeam's importer, and compares the images
# statistically (scripts/mitsuba/compare.py; README.md, "Mitsuba 3 scenes").
#
#   scripts/mitsuba/compare.sh            # 64x64, 64 spp, 8 seeds per renderer
#   scripts/mitsuba/compare.sh --fast     # 32x32, 32 spp, 6 seeds (the CI step)
#
# The virtual environment lives in target/mitsuba-venv (MITSUBA_VENV overrides it);
# the images and the report go to target/mitsuba-compare (--out). Mitsuba is pinned
# (3.9.1): with the fixed seeds the outcome is then the same on every run.
set -euo pipefail
cd "$(dirname "$0")/../.."
venv="${MITSUBA_VENV:-target/mitsuba-venv}"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
if ! "$venv/bin/python" -c "import mitsuba, numpy" 2>/dev/null; then
    "$venv/bin/pip" install --quiet mitsuba==3.9.1 numpy
fi
cargo build --release --quiet
exec "$venv/bin/python" scripts/mitsuba/compare.py --hashbeam target/release/hashbeam "$@"
