#!/usr/bin/env python3
"""Fit silk-ward to a gonio session with SciPy's differential evolution and with gonio.

Usage: python3 benches/peers/scipy_de.py [SESSION] [--runs N]

Two data sets, unless SESSION is given: the default-plan session on the
simulator (`gonio sweep --seed 2`), and a synthetic set gonio never measured
(silk-ward with a different truth, 1 % noise, 1 200 directions drawn over the
hemisphere at three orientations). On each, two fits: joint (the anisotropic
silk-ward over all samples) and per orientation (the isotropic variant, αy = αx
and φ0 = 0, on each orientation's samples; times and costs summed over the
orientations). Both tools minimise the same objective — Löw's log metric on
cosine-weighted values over every sample with θ ≤ 80° — over the same bounds,
with the same parameters searched on a log scale. SciPy's objective is
vectorised over the whole population (`vectorized=True`), and its result is
polished by L-BFGS-B (SciPy's default); its time is the optimisation alone.
gonio's wall time is the whole `gonio fit` process (reading the CSV, the fit,
the uncertainty propagation and writing fit/), so it is, if anything, overstated.

Needs numpy and scipy (`pip install numpy scipy`) and a release build
(`cargo build --release`).
"""

import argparse
import csv
import math
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np
from scipy.optimize import differential_evolution

ROOT = Path(__file__).resolve().parents[2]
GONIO = ROOT / "target" / "release" / "gonio"

# name, lo, hi, log — as src/brdf/models.rs gives them for silk-ward.
PARAMS = [
    ("rho_d", 0.0, 1.0, False),
    ("k", 0.5, 1.5, False),
    ("c_r", 0.0, 5.0, False),
    ("w_r", 0.02, 1.0, True),
    ("rho_s", 0.0, 1.0, False),
    ("alpha_x", 0.005, 0.6, True),
    ("alpha_y", 0.005, 0.6, True),
    ("phi0_deg", -90.0, 90.0, False),
]


def directions(theta, phi):
    t, p = np.radians(theta), np.radians(phi)
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def silk_ward(p, L, V):
    """f_r of silk-ward (docs/models.md §5); p has shape (8,) or (8, S), L and V (3, n)."""
    rho_d, k, c_r, w_r, rho_s, ax, ay, phi0 = (q[..., None] for q in p)
    lz, vz = L[2], V[2]
    h = L + V
    h = h / np.linalg.norm(h, axis=0)
    b = np.stack([L[0] - V[0], L[1] - V[1], L[2] + V[2]])
    b = b / np.linalg.norm(b, axis=0)
    tan2_b = np.maximum(1.0 - b[2] ** 2, 0.0) / b[2] ** 2
    diffuse = rho_d / math.pi * (k + 1.0) * 0.5 * (lz * vz) ** (k - 1.0) * (1.0 + c_r * np.exp(-tan2_b / w_r**2))
    s, c = np.sin(np.radians(phi0)), np.cos(np.radians(phi0))
    hx = h[0] * c + h[1] * s
    hy = -h[0] * s + h[1] * c
    e = ((hx / ax) ** 2 + (hy / ay) ** 2) / h[2] ** 2
    lobe = rho_s * np.exp(-e) / (4.0 * math.pi * ax * ay * np.sqrt(lz * vz))
    return diffuse + lobe


def check_reference():
    """The numpy model must match docs/models.md's reference values, or the comparison is void."""
    geoms = [(0, 0, 30, 180), (60, 0, 60, 180), (60, 0, 40, 0), (45, 0, 30, 90)]
    want = [0.2506282949, 0.3405817221, 0.3578274961, 0.1661739104]
    g = np.array(geoms, dtype=float).T
    got = silk_ward(np.array([0.5, 0.8, 1.5, 0.3, 0.05, 0.15, 0.35, 10.0]), directions(g[0], g[1]), directions(g[2], g[3]))
    assert np.allclose(got, want, rtol=1e-9, atol=0), (got, want)


def read_csv(path):
    rows = []
    with open(path) as f:
        lines = (line for line in f if not line.startswith("#"))
        for r in csv.DictReader(lines):
            ti, pi, to, po = (float(r[k]) for k in ("theta_i_deg", "phi_i_deg", "theta_o_deg", "phi_o_deg"))
            y = float(r["brdf_Y_sr"])
            o = float(r.get("orientation_deg", 0) or 0)
            if math.isfinite(y) and y >= 0 and ti <= 80 and to <= 80:
                rows.append((ti, pi, to, po, y, o))
    a = np.array(rows).T
    return directions(a[0], a[1]), directions(a[2], a[3]), a[4], a[5]


def write_synthetic(path, n=1200, seed=7):
    """silk-ward with a truth unlike the simulator's sample, 1 % noise, three orientations."""
    truth = np.array([0.35, 1.1, 0.8, 0.15, 0.08, 0.12, 0.3, 25.0])
    rng = np.random.default_rng(seed)
    cmax = math.cos(math.radians(80))
    ti = np.degrees(np.arccos(1 - rng.random(n) * (1 - cmax)))
    to = np.degrees(np.arccos(1 - rng.random(n) * (1 - cmax)))
    pi, po = rng.random(n) * 360 - 180, rng.random(n) * 360 - 180
    o = np.repeat([0.0, 45.0, 90.0], n // 3)
    # Directions in the sample frame, as a session's are: the orientation only groups them.
    f = silk_ward(truth, directions(ti, pi), directions(to, po)) * (1 + 0.01 * rng.standard_normal(n))
    with open(path, "w") as out:
        out.write("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,brdf_Y_sr,orientation_deg\n")
        for row in zip(ti, pi, to, po, f, o):
            out.write("%.4f,%.4f,%.4f,%.4f,%.8e,%g\n" % row)


def to_params(x):
    """Search coordinates (log10 for log parameters) to parameters; x is (8,) or (8, S)."""
    out = np.array(x, dtype=float, copy=True)
    for i, (_, _, _, log) in enumerate(PARAMS):
        if log:
            out[i] = 10.0 ** out[i]
    return out


def scipy_fit(L, V, y, seed, isotropic=False):
    c = L[2]
    target = np.log1p(y * c)
    # The isotropic variant searches αx only; αy follows it and φ0 is 0.
    searched = [i for i in range(len(PARAMS)) if not (isotropic and PARAMS[i][0] in ("alpha_y", "phi0_deg"))]

    evaluations = 0

    def cost(x):
        nonlocal evaluations
        evaluations += 1 if x.ndim == 1 else x.shape[1]
        full = np.zeros((len(PARAMS),) + x.shape[1:])
        full[searched] = x
        p = to_params(full)
        if isotropic:
            p[6] = p[5]
            p[7] = 0.0
        f = silk_ward(p, L, V)
        return np.mean((np.log1p(f * c) - target) ** 2, axis=-1)

    bounds = [
        (math.log10(lo), math.log10(hi)) if log else (lo, hi)
        for i, (_, lo, hi, log) in enumerate(PARAMS)
        if i in searched
    ]
    t = time.perf_counter()
    r = differential_evolution(cost, bounds, seed=seed, vectorized=True, updating="deferred")
    # Population members evaluated, and L-BFGS-B's evaluations in the polish.
    return time.perf_counter() - t, float(r.fun), evaluations


def gonio_fit(data, mode, seed):
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        subprocess.run(
            [str(GONIO), "fit", str(data), "--models", "silk-ward", "--mode", mode, "--seed", str(seed), "--out", out],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        wall = time.perf_counter() - t
        fits = tomllib.loads((Path(out) / "summary.toml").read_text())["fits"]
        return wall, sum(float(f["log"]) for f in fits), sum(int(f["evaluations"]) for f in fits)


def compare(name, data, runs):
    """Both tools on `data`, joint and per orientation; returns True if gonio meets the goal."""
    L, V, y, o = read_csv(data)
    ok = True
    for mode in ("joint", "per-orientation"):
        results = {"scipy differential_evolution": [], "gonio fit": []}
        # gonio's runs first, each tool's runs together: numpy's BLAS threads spin
        # for a while after SciPy's work and would take the cores from a gonio run
        # started right after it.
        for seed in range(1, runs + 1):
            results["gonio fit"].append(gonio_fit(data, mode, seed))
        for seed in range(1, runs + 1):
            if mode == "joint":
                results["scipy differential_evolution"].append(scipy_fit(L, V, y, seed))
            else:
                parts = [scipy_fit(L[:, o == g], V[:, o == g], y[o == g], seed, True) for g in np.unique(o)]
                results["scipy differential_evolution"].append(tuple(sum(v) for v in zip(*parts)))
        print(f"\n{name}, {y.size} samples, silk-ward {mode}, {runs} seeds each")
        print("| tool | median wall | median cost | best cost | worst cost | median evaluations |")
        print("|---|---|---|---|---|---|")
        med = {}
        for tool, rs in results.items():
            walls, costs, evals = zip(*rs)
            med[tool] = (statistics.median(walls), statistics.median(costs))
            print(
                f"| {tool} | {statistics.median(walls):.3f} s | {statistics.median(costs):.6e} | "
                f"{min(costs):.6e} | {max(costs):.6e} | {statistics.median(evals):.0f} |"
            )
        s, g = med["scipy differential_evolution"], med["gonio fit"]
        print(f"gonio is {s[0] / g[0]:.1f}x faster; median cost ratio gonio/scipy {g[1] / s[1]:.4f}")
        ok = ok and s[0] / g[0] >= 30 and g[1] <= s[1] * 1.01
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session", nargs="?")
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    check_reference()
    with tempfile.TemporaryDirectory() as tmp:
        sets = []
        if a.session:
            sets.append((a.session, Path(a.session) / "measurements.csv"))
        else:
            session = Path(tmp) / "s"
            subprocess.run(
                [str(GONIO), "sweep", "--seed", "2", "--out", str(session)],
                check=True,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            sets.append(("default session", session / "measurements.csv"))
            synthetic = Path(tmp) / "synthetic.csv"
            write_synthetic(synthetic)
            sets.append(("synthetic silk-ward", synthetic))
        ok = all([compare(name, data, a.runs) for name, data in sets])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
