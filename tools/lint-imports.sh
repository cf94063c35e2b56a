#!/usr/bin/env bash
# The import contracts of pyproject.toml ([tool.importlinter]) on the installed package layout.
# grimp finds a package's modules by walking its directory, and some subpackages live elsewhere
# (setuptools package-dir: qbotd.drivers → drivers/, qbotd.behaviors → behaviors/, qbotd.defaults →
# config/), so, as tools/typecheck.sh does for mypy, check a tree of symlinks shaped like the
# installed package.  The contracts name those packages as layers, so plain `lint-imports` on the
# editable install fails ("Missing layer") instead of silently skipping them.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
python=${PYTHON:-$repo/.venv/bin/python}
tree="$repo/build/importgraph"
rm -rf "$tree" && mkdir -p "$tree"
"$python" - "$repo" "$tree" <<'PY'
import os, sys, tomllib
from pathlib import Path
repo, tree = Path(sys.argv[1]), Path(sys.argv[2])
mapping = tomllib.loads((repo / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
for package, folder in sorted(mapping.items(), key=lambda kv: kv[0].count(".")):
    target = tree.joinpath(*package.split("."))
    if package.count(".") == 0:
        target.mkdir(parents=True)
        for entry in sorted((repo / folder).iterdir()):
            os.symlink(entry, target / entry.name)
    else:
        os.symlink(repo / folder, target)
PY
cd "$tree"
PYTHONPATH="$tree" exec "${LINT_IMPORTS:-$repo/.venv/bin/lint-imports}" --no-cache "$@" "$repo/pyproject.toml"
