#!/bin/sh
# Regenerates tests/data/wave/*.json (the encircled-energy references of tests/wave_optics.rs)
# with the independent numpy wave-optics reference. Run from the repository root:
#   sh reference/make_wave_data.sh
set -e
PY=${PYTHON:-/work/venvs/mitsuba/bin/python}
D=tests/data/wave
C="--r-max 12 --radii 241"
$PY reference/wave_psf.py $C --out $D/airy.json
$PY reference/wave_psf.py $C --zernike 11:0.126 --out $D/z11_0126.json
for w in 0.5 1 2; do
  $PY reference/wave_psf.py $C --defocus-waves $w --out $D/defocus_$w.json
  $PY reference/wave_psf.py $C --convolve-defocus-waves $w --out $D/defocus_conv_$w.json
done
$PY reference/wave_psf.py $C --blades 6 --rotation-deg 0 --out $D/hex6.json
