# Sourced by the experiments/device_*.sh scripts: from the repository root, names the
# card, installs the package where it does not import (`pip install -e .`; a lent
# machine reaches no network, so the dependencies must be there already) and prints
# JAX's devices. Sets PY (the interpreter: $PYTHON, default python) and DEST ($OUT, the
# folder whose files come back from a lent machine, created when set).
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PY=${PYTHON:-python}
nvidia-smi -L || echo "nvidia-smi: no GPU listed"
if ! "$PY" -c "import edla_jax" 2>/dev/null; then
  "$PY" -m pip install -q --no-deps -e . || "$PY" -m pip install -q -e .
fi
"$PY" -c "import jax; print('jax', jax.__version__, jax.devices())"
DEST=${OUT:-}
if [ -n "$DEST" ]; then mkdir -p "$DEST"; fi
