#!/bin/bash
# Side-by-side speed of two revisions of the agent on one machine: `beyond bench agent --json` of
# revision OLD (checked out in a temporary git worktree) and of the working tree, alternated RUNS
# times, each pinned to one core. Prints one JSON line per run, prefixed "old" or "new".
#
#   scripts/bench_pair.sh OLD_REV [RUNS] [extra bench arguments...]
#   scripts/bench_pair.sh 1e24a53 3
set -euo pipefail
old_rev=${1:?usage: scripts/bench_pair.sh OLD_REV [RUNS] [bench args...]}
runs=${2:-3}
shift $(( $# >= 2 ? 2 : 1 ))
repo=$(git rev-parse --show-toplevel)
py=${PYTHON:-python}
tree=$(mktemp -d)
git -C "$repo" worktree add -q --detach "$tree" "$old_rev"
trap 'git -C "$repo" worktree remove --force "$tree"' EXIT
bench() {  # $1: source tree, $2: label
  (cd "$1" && PYTHONPATH="$1/src" taskset -c 0 "$py" -c \
    "import sys; from beyond.cli import main; sys.exit(main(['bench', 'agent', '--json'] + sys.argv[1:]))" "${@:3}" \
    2>/dev/null | tail -1 | sed "s/^/$2 /")
}
for _ in $(seq "$runs"); do
  bench "$tree" old "$@"
  bench "$repo" new "$@"
done
