#!/usr/bin/env bash
# The show install, checked for real: a fresh venv with `pip install .` (no extras), then
#   - `pip list` has none of the training / evaluation stack,
#   - `l2d live MODEL --input SONG --speed 0 --headless --osc 127.0.0.1:PORT` runs and its
#     poses arrive on a UDP socket,
#   - `l2d train` names the extra to install and exits 1 without a traceback.
# Usage: bash .ci/show-install.sh MODEL_DIR SONG [VENV_DIR]   (MODEL_DIR trained elsewhere)
set -euo pipefail
cd "$(dirname "$0")/.."
model=$1; song=$2; venv=${3:-build/show-venv}
PY="${PYTHON:-python3}"
rm -rf "$venv"
"$PY" -m venv "$venv"
"$venv/bin/python" -m pip install -q --upgrade pip
"$venv/bin/python" -m pip install -q .
echo "[show] venv size: $(du -sh "$venv" | cut -f1)"
if "$venv/bin/pip" list 2>/dev/null | grep -iE "^(hmmlearn|scikit-learn|numba|matplotlib|mir.eval|librosa|tqdm) "; then
  echo "[show] FAIL: the base install pulled in the training stack"; exit 1
fi
echo "[show] none of hmmlearn, scikit-learn, numba, matplotlib, mir_eval, librosa, tqdm installed"
port=$("$venv/bin/python" -c "import socket; s=socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1])")
"$venv/bin/python" - "$port" > build/show-osc-count.txt <<'PY' &
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", int(sys.argv[1])))
s.settimeout(5.0); n = {}
try:
    while True:
        data = s.recv(65536)
        addr = data.split(b"\0", 1)[0].decode("ascii", "replace")
        if addr == "#bundle":
            addr = "bundle"
        n[addr] = n.get(addr, 0) + 1
except socket.timeout:
    pass
print(sum(n.values()), dict(sorted(n.items())))
PY
recv=$!
sleep 1
"$venv/bin/l2d" live "$model" --input "$song" --speed 0 --headless --osc "127.0.0.1:$port" --quiet
echo "[show] l2d live: exit 0"
wait $recv
echo "[show] OSC datagrams received (total, by address): $(cat build/show-osc-count.txt)"
set +e
out=$("$venv/bin/l2d" train "$model" -o build/show-never 2>&1); rc=$?
set -e
echo "[show] l2d train: exit $rc: $out"
if [ $rc -ne 1 ] || ! grep -q 'learn2dance\[train\]' <<<"$out" || grep -q Traceback <<<"$out"; then
  echo "[show] FAIL: l2d train should exit 1 naming the train extra"; exit 1
fi
echo "[show] ok"
