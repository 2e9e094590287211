#!/usr/bin/env bash
# Mutation check of the golden suites (docs/testing.md, "Mutations"): applies each mutation
# below to the kernel source in turn, runs the kernel's and the workspace integration tests,
# lists the tests that failed, and restores the file. Exits non-zero if a mutation no longer
# applies (the code moved: update the pattern) or if every test passed with it (the suite
# lost its teeth).
#
#   scripts/mutation-check.sh            # all mutations
#   scripts/mutation-check.sh halo       # one, by name
#
# Each run rebuilds the kernel and the test binaries (about 3 to 5 min per mutation on the
# project's 2-core VM). The files it edits must be clean in git (it restores them with
# `git checkout`).
set -euo pipefail
cd "$(dirname "$0")/.."

# name | file | perl substitution (applied once, must match)
MUTATIONS=(
    "nca-rho-sign|kernel/src/ops/nca.rs|s/\(hyp \+ nb\.rho_minus_one \* \(hyp/(hyp - nb.rho_minus_one * (hyp/"
    "fused-softmax-logits-0.95|kernel/src/ops/softmax.rs|s/let e = math::exp\(logits\[l \* n \+ j\] - m\);(\n\s+sum\.add\(e\);\n\s+num\.add)/let e = math::exp(0.95 * (logits[l * n + j] - m));\1/"
    "softmax-depth-logits-0.95|kernel/src/ops/softmax.rs|s/let e = math::exp\(logits\[l \* n \+ j\] - m\);/let e = math::exp(0.95 * (logits[l * n + j] - m));/"
    "halo-minus-one|kernel/src/net/tile.rs|s/let mut start = lo\.saturating_sub\(halo\);\n    let mut end = hi\.saturating_add\(halo\);/let halo = halo.saturating_sub(1);\n    let mut start = lo.saturating_sub(halo);\n    let mut end = hi.saturating_add(halo);/"
)

only="${1:-}"
status=0
for m in "${MUTATIONS[@]}"; do
    IFS='|' read -r name file subst <<<"$m"
    if [ -n "$only" ] && [[ "$name" != *"$only"* ]]; then
        continue
    fi
    if ! git diff --quiet -- "$file"; then
        echo "mutation-check: $file has uncommitted changes; commit or stash them first" >&2
        exit 2
    fi
    perl -0pi -e "$subst" "$file"
    if git diff --quiet -- "$file"; then
        echo "mutation-check: $name: the pattern no longer matches $file" >&2
        status=2
        continue
    fi
    trap 'git checkout -- "$file"' EXIT
    log="$(mktemp)"
    echo "== $name ($file)"
    cargo test -p adr-mvs-kernel -p adr-mvs-tests --no-fail-fast >"$log" 2>&1 || true
    git checkout -- "$file"
    trap - EXIT
    failed="$(grep -E '^test .* \.\.\. FAILED$' "$log" | sed -E 's/^test (.*) \.\.\. FAILED$/\1/' | sort -u || true)"
    if [ -z "$failed" ]; then
        if grep -q '^error' "$log"; then
            echo "mutation-check: $name: the mutated kernel did not build (log: $log)" >&2
        else
            echo "mutation-check: $name SURVIVED: every test passed (log: $log)" >&2
        fi
        status=1
        continue
    fi
    echo "$name is caught by $(echo "$failed" | wc -l) tests:"
    echo "$failed" | sed 's/^/  /'
    rm -f "$log"
done
exit "$status"
