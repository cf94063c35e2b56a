#!/usr/bin/env bash
# mypy --strict on the installed package layout.  mypy does not run setuptools' editable import
# hook, so mirror the package-dir mapping (qbotd.drivers → drivers/, qbotd.behaviors → behaviors/,
# qbotd.defaults → config/) in a tree of symlinks and check that.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
tree="$repo/build/typecheck"
rm -rf "$tree" && mkdir -p "$tree/qbotd"
for entry in "$repo"/qbotd/*; do ln -s "$entry" "$tree/qbotd/$(basename "$entry")"; done
ln -s "$repo/drivers" "$tree/qbotd/drivers"
ln -s "$repo/behaviors" "$tree/qbotd/behaviors"
ln -s "$repo/config" "$tree/qbotd/defaults"
cd "$tree"
exec "${MYPY:-$repo/.venv/bin/mypy}" --config-file "$repo/pyproject.toml" --cache-dir "$repo/build/mypy-cache" -p qbotd "$@"
