#!/usr/bin/env bash
# tools/timed.sh NAME CMD [ARG...]: run CMD, then print how long it took (make test prints
# every stage's time this way). Exits with CMD's status.
name="$1"
shift
start=$SECONDS
"$@"
rc=$?
echo "== $name: $((SECONDS - start)) s$([ "$rc" = 0 ] || echo ", exit $rc")"
exit "$rc"
