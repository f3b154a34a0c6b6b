# Shared by scripts/run and scripts/test (sourced, not run): make sure .venv
# exists and has the project installed with the given extras.
#
#   ensure_venv ""            # pip install -e .
#   ensure_venv "test,bench"  # pip install -e '.[test,bench]'
#
# The install runs again only when pyproject.toml (or the extras) changed
# since the last successful one: a stamp file in .venv records its hash.
# PYTHON=/path/to/python overrides the interpreter used to create .venv.

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"

find_python() {
    if [[ -n "${PYTHON:-}" ]]; then
        echo "$PYTHON"
        return
    fi
    local candidate
    for candidate in python3.11 python3; do
        if command -v "$candidate" >/dev/null 2>&1 &&
            "$candidate" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
            echo "$candidate"
            return
        fi
    done
    echo "error: Fetchwise needs Python 3.11 or newer (python3.11 or python3 on PATH, or PYTHON=...)" >&2
    return 1
}

ensure_venv() {
    local extras="$1"
    local python
    if [[ ! -x "$VENV/bin/python" ]]; then
        python="$(find_python)"
        echo "creating $VENV with $("$python" --version 2>&1)" >&2
        "$python" -m venv "$VENV"
    fi
    local spec="."
    if [[ -n "$extras" ]]; then spec=".[$extras]"; fi
    local stamp="$VENV/.fetchwise-installed${extras:+-${extras//,/-}}"
    local want
    want="$("$VENV/bin/python" -c 'import hashlib, sys; print(hashlib.sha256(open(sys.argv[1], "rb").read()).hexdigest())' "$ROOT/pyproject.toml") $spec"
    if [[ ! -f "$stamp" || "$(cat "$stamp")" != "$want" ]]; then
        echo "installing fetchwise ($spec) into .venv ..." >&2
        local log="$VENV/pip-install.log"
        # pip's output goes to a log, shown only when the install fails
        if ! (cd "$ROOT" && "$VENV/bin/python" -m pip install --disable-pip-version-check \
                -e "$spec") >"$log" 2>&1; then
            cat "$log" >&2
            echo "error: pip install -e '$spec' failed (log: $log)" >&2
            return 1
        fi
        echo "$want" >"$stamp"
    fi
}
