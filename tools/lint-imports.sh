#!/usr/bin/env bash
# The import contracts of pyproject.toml ([tool.importlinter]) on the installed package layout.
# grimp finds a package's modules by walking its directory, and qbotd.drivers / qbotd.behaviors live
# in drivers/ and behaviors/ (setuptools package-dir), so, as tools/typecheck.sh does for mypy,
# check a tree shaped like the installed package (qbotd/ with drivers/ and behaviors/ inside).
# The contracts name qbotd.drivers and qbotd.behaviors as layers, so running plain `lint-imports`
# on the editable install fails loudly instead of silently skipping them.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
tree="$repo/build/importgraph"
rm -rf "$tree" && mkdir -p "$tree/qbotd"
for entry in "$repo"/qbotd/*; do ln -s "$entry" "$tree/qbotd/$(basename "$entry")"; done
ln -s "$repo/drivers" "$tree/qbotd/drivers"
ln -s "$repo/behaviors" "$tree/qbotd/behaviors"
cd "$tree"
PYTHONPATH="$tree" exec "${LINT_IMPORTS:-$repo/.venv/bin/lint-imports}" --no-cache "$@" "$repo/pyproject.toml"
