#!/usr/bin/env bash
# Remake the README's pictures with the project's own renderer:
#   docs/explorer.png  the explorer window (a scripted run under Xvfb, the window's own screenshot)
#   docs/explorer.gif  a crowd of generated motions (headless EGL video frames -> GIF)
# Run from anywhere after `pip install -e .`; needs xvfb-run (apt-get install xvfb xauth).
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT

cat > "$tmp/window.json" <<'JSON'
[{"wait": "map_final", "timeout": 300}, {"click_map_point": 7}, {"wait": "motion", "timeout": 60},
 {"frames": 40}, {"screenshot": "docs/explorer.png"}]
JSON
xvfb-run -a -s "-screen 0 1600x900x24" modi-explorer --size 1440x810 --test-script "$tmp/window.json" \
  --test-report "$tmp/report.json"

python3 - "$tmp" <<'PY'
import sys
from explorer.state import ExplorerState, save_state
s = ExplorerState()
s.latent.seed = 3
s.crowd.n, s.crowd.spacing, s.crowd.jitter = 9, 1.6, 0.6
s.style.shape = "skinned"
save_state(s, sys.argv[1] + "/crowd.json")
PY
modi-explorer --headless --state "$tmp/crowd.json" --video "$tmp/crowd.mp4" --frames 64 --size 480x270
python3 - "$tmp/crowd.mp4" docs/explorer.gif <<'PY'
import sys
import imageio.v3 as iio
from PIL import Image
frames = [Image.fromarray(f).quantize(colors=96, method=Image.Quantize.MEDIANCUT) for f in iio.imread(sys.argv[1])[::2]]
frames[0].save(sys.argv[2], save_all=True, append_images=frames[1:], duration=66, loop=0, optimize=True)
PY
ls -l docs/explorer.png docs/explorer.gif
