"""Worked example (docs/gradients.md): the gradient of the heave's standard deviation with respect
to every target coordinate, through jr.resect on the demo video's tracked observations.

Runs ``jaxresect demo`` (or reuses ``--demo DIR``), reads its camera, targets and the tracked
observations, and differentiates the mean heave sigma over the video with respect to the
(n, 3) target coordinates: which target, moved which way, would most improve the heave's
precision.  Checked against central differences for the most influential coordinate.  Writes
``docs/figures/grad_sigma_heave.png``.

    python experiments/gradient_example.py [--demo jaxresect-demo]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxresect as jr  # noqa: E402
from jaxresect import io  # noqa: E402

jr.configure()

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demo", default=str(ROOT / "jaxresect-demo"))
    ap.add_argument("--frames", type=int, default=60, help="frames used (default 60)")
    a = ap.parse_args()
    demo = Path(a.demo)
    if not (demo / "run" / "observations.csv").exists():
        subprocess.run([sys.executable, "-m", "jaxresect.cli", "demo", "--out", str(demo),
                        "--no-progress"], check=True)
    cam = jr.Camera.load(next((demo / "input").glob("camera.*")))
    ids, X = io.read_targets(demo / "input" / "targets.csv")
    obs = io.read_observations(demo / "run" / "observations.csv", ids)
    uv = obs.xy[: a.frames]

    def mean_sigma_heave(XX):
        m = jr.resect(cam, XX, uv).motion()
        return jnp.mean(m.sigmas[1:, 2]) * 1e3          # mm

    X = jnp.asarray(X)
    value = float(mean_sigma_heave(X))
    g = np.asarray(jax.grad(mean_sigma_heave)(X))        # mm per m
    i, j = np.unravel_index(np.argmax(np.abs(g)), g.shape)
    h = 1e-5
    e = np.zeros_like(g)
    e[i, j] = h
    fd = (float(mean_sigma_heave(X + e)) - float(mean_sigma_heave(X - e))) / (2 * h)
    print(f"mean heave sigma {value:.4f} mm; largest |d/dX| at target {ids[i]} {'XYZ'[j]}: "
          f"{g[i, j]:.4f} mm/m (central difference {fd:.4f})")
    fig, ax = plt.subplots(figsize=(8, 3.6))
    x = np.arange(len(ids))
    for k, c in enumerate("XYZ"):
        ax.bar(x + (k - 1) * 0.27, g[:, k] * 1e-3, width=0.27, label=f"d/d{c}")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(x, ids, rotation=45, ha="right")
    ax.set_ylabel("d mean sigma_heave / d coordinate\n(mm per mm)")
    ax.set_title(f"demo video, {uv.shape[0]} frames: mean sigma_heave {value:.3f} mm")
    ax.legend(ncol=3, fontsize=8)
    fig.tight_layout()
    out = ROOT / "docs" / "figures" / "grad_sigma_heave.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
