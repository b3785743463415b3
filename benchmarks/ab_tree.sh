#!/usr/bin/env bash
# Pack the code of an earlier commit into .ab/ (git-ignored locally) for A/B runs on the GPU
# machine: carry ".ab" and `benchmarks/warp_gpu.sh` unpacks it at /tmp/NAME (default old).
# Usage, from the project root:  bash benchmarks/ab_tree.sh REV [NAME]   (NAME: old; unpacked at /tmp/NAME)
set -euo pipefail
rev=${1:?a commit}; name=${2:-old}
cd "$(git rev-parse --show-toplevel)"
grep -qx "/.ab/" .git/info/exclude || echo "/.ab/" >> .git/info/exclude
mkdir -p .ab
git archive "$rev" mjx_quad benchmarks assets pyproject.toml examples | gzip > ".ab/$name.tar.gz"
echo "A/B tree /tmp/$name: $(git log -1 --format='%h %s' "$rev")" > ".ab/REV.$name"
du -sh ".ab/$name.tar.gz"
