#!/usr/bin/env bash
# Rebuilds TrueposeSans.ttf from DejaVu Sans (see README.md). Needs fonttools (pip install fonttools).
set -euo pipefail
cd "$(dirname "$0")"
src=${1:-/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf}
pyftsubset "$src" \
  --unicodes='U+0020-007E,U+00A0-00FF,U+0370-03FF,U+00B0,U+03C3,U+00B5,U+0394,U+00B2,U+00B3,U+2212,U+00D7,U+2264,U+2265,U+00B1,U+00B7,U+2013,U+2014,U+2019,U+201C,U+201D,U+2026,U+2192,U+2713,U+2717,U+221A,U+221E,U+2030' \
  --layout-features='kern,liga' --no-hinting --desubroutinize --legacy-kern \
  --drop-tables+=FFTM,MATH --name-IDs='*' --name-languages='*' \
  --output-file=TrueposeSans.tmp.ttf
# Renamed (the Bitstream Vera licence asks modified fonts not to be called "Bitstream" or "Vera";
# the new name also keeps it from being mistaken for the full DejaVu Sans).
python3 - <<'PY'
from fontTools.ttLib import TTFont
f = TTFont("TrueposeSans.tmp.ttf", recalcTimestamp=False)
names = {1: "Truepose Sans", 3: "Truepose Sans (subset of DejaVu Sans 2.37)", 4: "Truepose Sans",
         6: "TrueposeSans", 16: "Truepose Sans"}
for rec in f["name"].names:
    if rec.nameID in names:
        rec.string = names[rec.nameID]
f.save("TrueposeSans.ttf")
PY
rm TrueposeSans.tmp.ttf
ls -l TrueposeSans.ttf
