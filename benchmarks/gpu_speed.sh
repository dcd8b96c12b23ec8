#!/usr/bin/env bash
# Training speed on a GPU machine: benchmarks/train_speed.py on --device cuda and, in the same call,
# on the CPU (one thread), written to $OUT (or benchmarks/results/) as train_speed_gpu.json and
# train_speed_cpu.json. One call of about 6 minutes.
#
# The GPU machine has CUDA torch, CMake, ninja, pybind11 and scikit-build-core but no network and no
# box2d or gymnasium: they travel as wheels in .whl/ (git-ignored), fetched here, where pip works:
#
#   echo /.whl/ >> .git/info/exclude
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
#       --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
#       -d .whl box2d==2.3.10 gymnasium farama-notifications
#
# and then, on the GPU machine, from the repository's root (carrying .whl):
#
#   bash benchmarks/gpu_speed.sh
set -euo pipefail
cd "$(dirname "$0")/.."
out=${OUT:-benchmarks/results}
site=/tmp/coil-site

python3 -m pip install -q --no-index --no-deps --no-compile --target "$site" .whl/*.whl
# coil itself, built there with the machine's own build tools (its C++ kernel needs a compiler)
python3 -m pip install -q --no-index --no-deps --no-build-isolation --target "$site" .
export PYTHONPATH=$site OMP_NUM_THREADS=1 PYTHONUNBUFFERED=1
python3 -c "import torch, coil; assert torch.cuda.is_available(), 'no CUDA device'; print(torch.cuda.get_device_name(), 'torch', torch.__version__)"

python3 benchmarks/train_speed.py --device cuda --steps 500 --rounds 1 --out "$out/train_speed_gpu.json"
python3 benchmarks/train_speed.py --device cpu --steps 300 --rounds 1 --out "$out/train_speed_cpu.json"
