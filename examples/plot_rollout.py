"""Load a rollout.npz and plot position error, energy, inputs and disturbance to a PNG.

Without ``--rollout`` it first flies 1.5 s of task 1 with DE-CCM (``decm-mj run``) into
the output directory. Arrays are described in docs/run-contract.md.

    .venv/bin/python examples/plot_rollout.py [--rollout runs/x/rollout.npz] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display needed
import matplotlib.pyplot as plt
import numpy as np

from decm_mj.cli import main as decm_mj_cli  # the `decm-mj` command


def plot(rollout: Path, png: Path) -> None:
    with np.load(rollout) as z:
        t, x, x_ref, u, u_ref = z["t"], z["x"], z["x_ref"], z["u"], z["u_ref"]
        energy, d_true, d_est = z["energy"], z["d_true"], z["d_est"]
    error = np.hypot(*(x[:, :2] - x_ref[:, :2]).T)
    fig, ax = plt.subplots(4, 1, figsize=(7, 9), sharex=True)
    ax[0].plot(t, error)
    ax[1].semilogy(t, energy)
    for i, c in enumerate(("C0", "C1")):
        ax[2].plot(t, u[:, i], c, label=f"u{i + 1}")
        ax[2].plot(t, u_ref[:, i], c + "--", label=f"u*{i + 1}")
        ax[3].plot(t, d_true[:, i], c, label=f"d{i + 1} true")
        ax[3].plot(t, d_est[:, i], c + ":", label=f"d{i + 1} estimated")
    for a, label in zip(ax, ("||p - p*|| (m)", "energy E", "thrust (N)", "disturbance (N)"),
                        strict=True):
        a.set_ylabel(label)
    ax[2].legend(fontsize=7, ncol=2)
    ax[3].legend(fontsize=7, ncol=2)
    ax[3].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rollout", type=Path, help="a rollout.npz (default: fly a short run)")
    p.add_argument("--out", type=Path, help="output directory (default: a temp dir)")
    args = p.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="decm-"))
    out.mkdir(parents=True, exist_ok=True)
    rollout = args.rollout
    if rollout is None:
        status = decm_mj_cli(["run", "--task", "task1", "--duration", "1.5", "--out",
                              str(out / "run"), "--no-recording", "--quiet"])
        if status != 0:
            return status
        rollout = out / "run" / "rollout.npz"
    png = out / "rollout.png"
    plot(rollout, png)
    print(f"wrote {png} ({png.stat().st_size} bytes) from {rollout}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
