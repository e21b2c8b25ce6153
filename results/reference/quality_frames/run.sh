#!/bin/bash
# run.sh NAME syn|7s ARGS... : ../quality_keyframes/run.sh into $RUNS (default /work/runs/qual3), the synthetic
# scene from the checkout's own generated copy (GT poses, octree mapper, reduced evaluation; EVAL=full: the protocol)
RUNS=${RUNS:-/work/runs/qual3} SYN_DATA="" exec "$(dirname "$0")/../quality_keyframes/run.sh" "$@"
