#!/usr/bin/env bash
# Usage: scripts/longest-functions.sh [N]
#
# The N (default 10) longest functions in src/ and services/, longest first, as a Markdown table
# (docs/architecture.md, "The longest functions").
#
# Counting rule: a function is what Universal Ctags (package universal-ctags) tags as a C++
# function definition (kind f, which includes member functions defined out of class); its length
# is the number of lines from the line that names it to the line of its closing brace, both
# included, as ctags reports them (fields line: and end:). Blank and comment lines count; a
# lambda counts toward the function that holds it. Generated code (the build tree) is not read.
set -euo pipefail
N=${1:-10}
cd "$(dirname "$0")/.."
CTAGS=$(command -v ctags-universal || command -v ctags || true)
[ -n "$CTAGS" ] || { echo "longest-functions.sh: needs Universal Ctags (apt-get install universal-ctags)" >&2; exit 1; }
"$CTAGS" --version 2>/dev/null | grep -q "Universal Ctags" ||
  { echo "longest-functions.sh: $CTAGS is not Universal Ctags (apt-get install universal-ctags)" >&2; exit 1; }
echo "| lines | function | where |"
echo "| ---: | --- | --- |"
"$CTAGS" --languages=C++ --kinds-C++=f --fields=+neS --extras=+q -o - -R src services |
  awk -F'\t' '{
    ln = ""; en = ""; scope = "";
    for (i = 4; i <= NF; i++) {
      if ($i ~ /^line:/) ln = substr($i, 6);
      if ($i ~ /^end:/) en = substr($i, 5);
      if ($i ~ /^(class|struct|namespace):/) { scope = $i; sub(/^[a-z]+:/, "", scope) }
    }
    if (ln == "" || en == "") next;
    name = $1;
    if (index(name, "::") == 0 && scope != "") name = scope "::" name;
    gsub(/__anon[0-9a-f]+/, "(anonymous)", name);
    print (en - ln + 1) "\t" name "\t" $2 ":" ln;
  }' |
  sort -t$'\t' -k3,3 -u | sort -t$'\t' -k1,1nr -k3,3 | awk -v n="$N" 'NR <= n' |
  awk -F'\t' '{ printf "| %d | `%s` | %s |\n", $1, $2, $3 }'
