#!/usr/bin/env bash
# One edit of each kind on a real file (docs/performance.md). Run from an empty directory:
#   bash /path/to/repo/docs/measure/real-file-edits.sh
# Needs a release build (cargo build --release -p meshpad-cli), assimp-testmodels and Pillow.
set -e
m="$(cd "$(dirname "$0")/../.." && pwd)/target/release/meshpad"
f=/usr/share/assimp/models/STL/sphereWithHole.stl
V=top-front
$m sketch $f --view $V -o old.png
python3 - <<'PY'
from PIL import Image, ImageDraw
old = Image.open("old.png").convert("RGB")
w, h = old.size
er = old.copy(); ImageDraw.Draw(er).rectangle([0, 0, w, h // 2], fill="white"); er.save("erased.png")
dr = old.copy(); d = ImageDraw.Draw(dr); d.rectangle([int(w*.70), int(h*.15), int(w*.92), int(h*.55)], outline="black"); dr.save("drawn.png")
ad = old.copy(); d = ImageDraw.Draw(ad); d.rectangle([int(w*.70), int(h*.15), int(w*.92), int(h*.55)], outline=(255,0,0)); ad.save("add-split.png")
de = old.copy(); px = de.load()
for y in range(h // 2):
    for x in range(w):
        if px[x, y] != (255, 255, 255): px[x, y] = (255, 0, 0)
de.save("delete-split.png")
PY
echo "== edit (erase)"; $m edit $f --view $V --old old.png --new erased.png -o erase.glb --sketch-out s-erase.png
echo "== edit (draw)"; $m edit $f --view $V --old old.png --new drawn.png -o draw.glb --sketch-out s-draw.png
echo "== add (explicit split)"; $m add $f add-split.png --view $V -o add.glb
echo "== delete (explicit split)"; $m delete $f delete-split.png --view $V -o delete.glb
echo "== generate"; $m generate "$(dirname "$m")/../../examples"/sketches/chair.png --view top-front-left -o gen.glb --sketch-out s-gen.png
