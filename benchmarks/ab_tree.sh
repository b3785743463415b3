#!/usr/bin/env bash
# Pack the code of an earlier commit into .ab/ (git-ignored locally) for A/B runs on the GPU
# machine: carry ".ab" and `benchmarks/warp_gpu.sh` unpacks it at /tmp/old.
# Usage, from the project root:  bash benchmarks/ab_tree.sh REV
set -euo pipefail
rev=${1:?a commit}
cd "$(git rev-parse --show-toplevel)"
grep -qx "/.ab/" .git/info/exclude || echo "/.ab/" >> .git/info/exclude
mkdir -p .ab
git archive "$rev" mjx_quad benchmarks assets pyproject.toml examples | gzip > .ab/old.tar.gz
echo "A/B tree: $(git log -1 --format='%h %s' "$rev")" > .ab/REV
du -sh .ab/old.tar.gz
