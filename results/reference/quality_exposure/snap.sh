#!/bin/bash
# snap.sh [REV]: a `git archive` of REV (default HEAD) in /work/runs/expo3/src-REV (with REV in its file REV), so that runs
# started from it load one commit's code while the worktree is edited; prints the folder
top=$(git -C "$(dirname "$0")" rev-parse --show-toplevel); rev=$(git -C "$top" rev-parse --short "${1:-HEAD}"); dst=/work/runs/expo3/src-$rev
if [ ! -d "$dst" ]; then mkdir -p "$dst" && git -C "$top" archive "$rev" | tar -x -C "$dst" && echo "$rev" > "$dst/REV"; fi
echo "$dst"
