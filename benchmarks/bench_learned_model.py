"""Per-call cost of the learned model d_hat(x) (one state), printed as a table.

Run: OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_learned_model.py
Rows: the numpy evaluator, the numba kernel called from Python, the kernel inside a numba
loop (per sample), the casadi Function (MX) and the torch module in eval mode (float64);
for the cached ``good`` model if it exists (else an untrained network of the same
architecture), and the authors' 256-256-64-8 width for comparison. Columns: median and
p99 (us) over batches of 25 calls.
"""

from __future__ import annotations

import time

import numba
import numpy as np
import torch
from _timing import per_call_us

from decm_mj.learning import ExportedMLP, load_learned_model, mlp_forward
from decm_mj.learning.network import SNMLP, NetworkConfig
from decm_mj.learning.recipes import DEFAULT_NETWORK, model_path

X = np.array([5.0, 5.0, 0.1, 0.3, -0.2, 0.1])


@numba.njit(cache=True)
def _loop(act, table, params, x, n):
    out = np.empty(2)
    s = 0.0
    for _ in range(n):
        mlp_forward(act, table, params, x, out)
        s += out[0]
    return s


def rows_for(label: str, model: ExportedMLP, net: SNMLP | None):
    act, table, params = model.numba_params
    out = np.empty(2)
    fn = model.casadi_function()
    _loop(act, table, params, X, 10)
    n = 20000
    t0 = time.perf_counter()
    _loop(act, table, params, X, n)
    in_loop = (time.perf_counter() - t0) / n * 1e6
    rows = [
        (label, "numpy", *per_call_us(lambda: model(X), batches=2000, warmup=100)),
        (label, "numba from Python", *per_call_us(
            lambda: mlp_forward(act, table, params, X, out), batches=2000, warmup=100)),
        (label, "numba in a numba loop", in_loop, float("nan")),
        (label, "casadi Function (MX)", *per_call_us(lambda: fn(X), batches=400)),
    ]
    if net is not None:
        z = torch.tensor(X[[0, 1, 3, 4]])
        with torch.no_grad():
            rows.append((label, "torch eval float64", *per_call_us(lambda: net(z), batches=400)))
    return rows


def main() -> None:
    torch.set_num_threads(1)
    rows = []
    if model_path("good").exists():
        rows += rows_for("good (cached)", load_learned_model("good"), None)
    for label, cfg in (("default architecture", DEFAULT_NETWORK),
                       ("authors' 256-256-64-8", NetworkConfig(hidden=(256, 256, 64, 8)))):
        net = SNMLP(cfg)
        net.finalize()
        rows += rows_for(label, ExportedMLP.from_network(net), net)
    print(f"{'model':<24} {'evaluator':<24} {'median us':>10} {'p99 us':>10}")
    for label, name, med, p99 in rows:
        print(f"{label:<24} {name:<24} {med:>10.2f} {p99:>10.2f}")


if __name__ == "__main__":
    main()
