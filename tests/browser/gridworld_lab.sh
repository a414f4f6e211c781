#!/usr/bin/env bash
# Opens figures/gridworld_lab.html from disk in headless Chromium, drives it through its URL
# hash (MDP, ε, space, attack), and checks that the worst return it displays is the one in
# figures/tables/gridworld.md, at several ε/space settings; also that it rendered in under a
# second, and that the Lemma 1 row it shows is the table's. Installs Debian's chromium if it
# is missing (the CI machine is Debian 12, root). Writes a screenshot to
# ${SCREENSHOT:-/tmp/gridworld_lab.png}.
set -euo pipefail
cd "$(dirname "$0")/../.."

PAGE="$PWD/figures/gridworld_lab.html"
TABLE="figures/tables/gridworld.md"
BOUNDS="figures/tables/gridworld_bounds.md"
[[ -f "$PAGE" ]] || { echo "missing $PAGE: run cargo run --release --bin experiment -- gridworld" >&2; exit 1; }

if ! command -v chromium >/dev/null; then
  echo "== installing chromium"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium >/dev/null
fi
chromium --version

PROFILE_DIR="$(mktemp -d)"
trap 'rm -rf "$PROFILE_DIR"' EXIT
browse() { # browse <hash> <extra chromium flags...>: the DOM after the page's (synchronous) script ran;
  # no virtual time, so the page's render-ms is wall time since navigation start
  local hash="$1"; shift
  timeout 60 chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
    --disable-background-networking --disable-component-update --disable-sync \
    --user-data-dir="$PROFILE_DIR" "$@" "file://$PAGE#$hash" 2>/dev/null
}
text_of() { # text_of <id> < dom: the text of the element with that id
  sed -n "s/.*id=\"$1\"[^>]*>\([^<]*\)<.*/\1/p" | head -n1
}
# The table's "min return from S" of <section heading prefix> at <eps> and <space>.
table_return() {
  awk -v sec="$1" -v eps="$2" -v sp="$3" -F' \\| ' '
    /^## / { on = index($0, sec) > 0 }
    on && $1 == "| " eps && $2 == sp { gsub(/\*/, "", $5); print $5; exit }' "$TABLE"
}

fail=0
checks=0
for setting in "prop1 0 H3" "prop1 1 H1" "prop1 2 H2" "prop1 2 H3" "prop2 1 H2" "prop2 1 H3" "prop2 3 H1"; do
  read -r mdp eps space <<<"$setting"
  case "$mdp" in prop1) sec="## Proposition 1" ;; prop2) sec="## Proposition 2" ;; esac
  want="$(table_return "$sec" "$eps" "$space")"
  dom="$(browse "mdp=$mdp&eps=$eps&space=$space&attack=two-stage" --dump-dom)"
  got="$(text_of worst-return <<<"$dom")"
  shown_eps="$(text_of eps-name <<<"$dom")"
  ms="$(text_of render-ms <<<"$dom")"
  if [[ -n "$want" && "$got" == "$want" && "$shown_eps" == "$eps" && -n "$ms" && "$ms" -lt 1000 ]]; then
    echo "ok   $mdp ε=$eps $space: page shows worst return $got = table's $want (rendered at ${ms} ms)"
  else
    echo "FAIL $mdp ε=$eps $space: page '$got' (ε '$shown_eps', ${ms:-?} ms) vs table '$want'"; fail=1
  fi
  checks=$((checks + 1))
done

# The attack's return and its Lemma 1 bound cell, against tables/gridworld.md and _bounds.md.
dom="$(browse "mdp=assumptions&eps=1&space=H3&attack=two-stage" --dump-dom)"
got="$(text_of attack-return <<<"$dom")"
want="$(awk -F' \\| ' '$1 == "| two-stage" { gsub(/\*/, "", $3); print $3 }' "$TABLE")"
bound_row="$(grep -F '| gridworld-assumptions | 1 | two-stage |' "$BOUNDS" | awk -F' \\| ' '{ print $11 }')"
if [[ "$got" == "$want" ]] && grep -qF "<td>$bound_row</td>" <<<"$dom"; then
  echo "ok   assumptions ε=1 two-stage: attack return $got = table's $want; Lemma 1 bound $bound_row shown"
else
  echo "FAIL assumptions ε=1 two-stage: attack return '$got' vs '$want', bound '$bound_row'"; fail=1
fi
checks=$((checks + 1))

browse "mdp=prop1&eps=2&space=H3&attack=two-stage&cell=7" \
  --screenshot="${SCREENSHOT:-/tmp/gridworld_lab.png}" --window-size=1200,900 >/dev/null
[[ -s "${SCREENSHOT:-/tmp/gridworld_lab.png}" ]] || { echo "FAIL no screenshot"; fail=1; }

echo "$checks checks, $([[ $fail == 0 ]] && echo all passed || echo FAILURES)"
exit "$fail"
