#!/usr/bin/env bash
# Regenerate the Python classes of the LCM message types (lcmtypes/*.lcm, package fovmpc_lcm) into
# src/fovmpc/realtime/fovmpc_lcm/ with the lcm-gen that ships in the lcm wheel. The output is committed.
#
# Usage: scripts/gen_lcm.sh            (uses $PYTHON, else the repo's .venv, else python3)
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ -n "${PYTHON:-}" ]]; then
    py="$PYTHON"
elif [[ -x "$root/.venv/bin/python" ]]; then
    py="$root/.venv/bin/python"
else
    py="python3"
fi

# lcm-gen lives in the wheel's bin directory next to the package (lcm.LCM_BIN_DIR).
gen="$("$py" - <<'PY'
import os
import lcm
print(os.path.realpath(os.path.join(lcm.LCM_BIN_DIR, "lcm-gen")))
PY
)"
if [[ ! -x "$gen" ]]; then
    gen="$(command -v lcm-gen || true)"
fi
if [[ -z "$gen" ]]; then
    echo "gen_lcm.sh: lcm-gen not found (pip install 'lcm>=1.5,<2')" >&2
    exit 1
fi

out="$root/src/fovmpc/realtime"
rm -rf "$out/fovmpc_lcm"
"$gen" --python --ppath "$out" "$root"/lcmtypes/*.lcm
# lcm-gen initialises a fixed-size byte array (byte name[N]) to b"", which encodes N bytes short: give it
# its N zero bytes (the signature of the signed types; fovmpc.realtime.signing)
"$py" - "$root" <<'PY'
import pathlib, re, sys
root = pathlib.Path(sys.argv[1])
for lcm in sorted((root / "lcmtypes").glob("*.lcm")):
    for name, n in re.findall(r"^\s*byte\s+(\w+)\[(\d+)\];", lcm.read_text(), flags=re.M):
        py = root / "src/fovmpc/realtime/fovmpc_lcm" / (lcm.stem + ".py")
        text = py.read_text()
        fixed = text.replace(f'self.{name} = b""', f"self.{name} = bytes({n})")
        if fixed == text:
            sys.exit(f"gen_lcm.sh: no default of {name} in {py.name}")
        py.write_text(fixed)
PY
echo "gen_lcm.sh: $("$gen" --version 2>&1 | head -n1) -> src/fovmpc/realtime/fovmpc_lcm/"
ls "$out/fovmpc_lcm"
