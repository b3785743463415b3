#!/usr/bin/env bash
# Pack NVIDIA Warp (the warp-lang wheel that mujoco-mjx[warp] pins, 149 MB) for the GPU machine,
# whose calls carry at most 64 MiB: without its CPU compiler, examples and tests, xz-compressed
# (about 79 MB), split into .warpa/ (28 MB, carried with .whl/ in a first call) and .warpb/ (the
# rest, carried alone in a second call on the same warm machine, within its 30 s idle window).
# Usage, from the project root:  bash benchmarks/warp_parts.sh [VERSION]
set -euo pipefail
top=$(git rev-parse --show-toplevel)
cd "$top"
version=${1:-1.18.0}
for d in .warpa .warpb; do grep -qx "/$d/" .git/info/exclude || echo "/$d/" >> .git/info/exclude; done
work=$(mktemp -d)
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
  --platform manylinux_2_28_x86_64 -d "$work" "warp-lang==$version"
(cd "$work" && mkdir x && cd x && python3 -m zipfile -e ../warp_lang-*.whl . \
  && rm -rf warp/examples warp/tests warp/bin/warp-clang.so \
  && tar cf - warp warp_lang-*.dist-info | xz -9 -T0 > ../warp.tar.xz)
rm -rf .warpa .warpb && mkdir .warpa .warpb
split -b 28000000 -d "$work/warp.tar.xz" "$work/part."
mv "$work/part.00" .warpa/ && mv "$work"/part.* .warpb/
du -sh .warpa .warpb
rm -rf "$work"
cat <<'LINES'
Then, on the GPU machine (benchmarks/warp_gpu.sh):
call 1, carry [".whl", ".warpa"]:        bash benchmarks/warp_gpu.sh first  'CMD; CMD'
call 2 at once, carry [".warpb"]:        bash benchmarks/warp_gpu.sh second 'CMD; CMD'
LINES
