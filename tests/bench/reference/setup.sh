#!/bin/sh
# The PyTorch anchor's Python: a venv at target/bench-venv with the pinned torch of
# requirements.txt. Never a dependency of ctin-exp or of CI: PyTorch's Linux wheel from PyPI pulls
# the CUDA libraries (about 5 GB on disk) even where only its CPU kernels run.
#   sh tests/bench/reference/setup.sh          (then: cargo bench --bench suite)
set -eu
cd "$(dirname "$0")/../../.."
venv=${CTIN_EXP_BENCH_VENV:-target/bench-venv}
python=${PYTHON:-python3}
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet -r tests/bench/reference/requirements.txt
"$venv/bin/python" -c 'import torch; print("torch", torch.__version__, "threads", torch.get_num_threads())'
