#!/usr/bin/env bash
# Create .venv with the newest Python >= 3.12 on this machine and install the package.
#   bash tools/bootstrap.sh        # runtime only
#   bash tools/bootstrap.sh test   # with the test extra
# arviz 1.x needs Python >= 3.12; on 3.11 pip would silently pick arviz 0.x.
set -euo pipefail
cd "$(dirname "$0")/.."
extra="${1:-}"

find_python() {
  local candidates=(python3.14 python3.13 python3.12 python3)
  # pyenv installs that are present but not on the active path
  for d in "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.1[2-9]*/bin; do
    [ -x "$d/python3" ] && candidates+=("$d/python3")
  done
  for p in "${candidates[@]}"; do
    if "$p" -c 'import sys; sys.exit(sys.version_info < (3, 12))' >/dev/null 2>&1; then
      echo "$p"; return 0
    fi
  done
  echo "error: no Python >= 3.12 found (tried: ${candidates[*]})" >&2
  return 1
}

if [ ! -x .venv/bin/python ]; then
  py="$(find_python)"
  echo "creating .venv with $("$py" --version 2>&1) ($py)"
  "$py" -m venv .venv
fi
target="."
if [ "$extra" = "test" ]; then target=".[test]"; fi
# uv installs what pip would (the newest releases that satisfy pyproject.toml) in a fraction of the time:
# 36 s against pip's 106 s from empty caches on this 2-core machine (issue 12: CI time). Its bytecode is
# compiled at install, as pip's is: with PYTHONDONTWRITEBYTECODE set (as here) the first imports would
# otherwise compile it in every process (17 s against 5 s). pip does the install where uv cannot be had.
if .venv/bin/python -m pip install -q "uv>=0.5" 2>/dev/null; then
  .venv/bin/python -m uv pip install -q --compile-bytecode --python .venv/bin/python -e "$target"
else
  echo "uv unavailable: installing with pip" >&2
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e "$target"
fi
