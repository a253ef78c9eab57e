"""Static plots (matplotlib; optional extra ``armtwin[plot]``)."""

from __future__ import annotations

import io

import numpy as np

from armtwin.errors import ArmtwinError
from armtwin.io import atomic_write


def plot_explain(res, ps, out_path) -> None:
    """Per-pose residuals: derived-minus-twin lengths and the TCP error of the twin's model."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ArmtwinError("--plot needs matplotlib; install it with: pip install 'armtwin[plot]'"
                           ) from None
    dev = res.per_sample_deviation() * 1000.0
    tcp_err = np.linalg.norm(res.samples_tcp - ps.tcp(res.samples_q), axis=1) * 1000
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    x = np.arange(1, len(dev) + 1)
    for j, k in enumerate(res.lengths):
        a1.plot(x, dev[:, j], "o-", label=k)
    a1.set_ylabel("derived - twin [mm]")
    a1.legend(ncol=4)
    a1.set_title(f"{res.robot}: per-pose parameter deviation ({res.source})")
    a2.bar(x, tcp_err)
    a2.set_ylabel("|TCP - model| [mm]")
    a2.set_xlabel("pose")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write(out_path, buf.getvalue())


def _pyplot():
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ArmtwinError("the picture needs matplotlib; install it with: pip install 'armtwin[plot]'") from None
    return plt


def plot_online(report: dict, out_path) -> None:
    """``demo --online``'s picture: per parameter the online estimate (± one standard error)
    over the arm's time, the twin in use (its swaps), the truth and the batch campaign's result
    (± std, at the right); the TCP error at every target visit and the largest TCP error of the
    twin in use over a lattice of free joint states."""
    plt = _pyplot()
    names = list(report["true"])
    hist = report["history"]
    t = np.array([h["t"] for h in hist])
    est = np.array([h["p"] if h["p"] is not None else [np.nan] * len(names) for h in hist], dtype=float)
    std = np.array([h["std"] if h["std"] is not None else [np.nan] * len(names) for h in hist], dtype=float)
    twin = np.array([h["twin_p"] for h in hist], dtype=float)
    true = np.array([h["true_p"] for h in hist], dtype=float)
    n = len(names)
    fig = plt.figure(figsize=(12, 2.2 * max(n, 3)))
    grid = fig.add_gridspec(n, 2, width_ratios=(1.1, 1.0))
    t_end = float(t.max()) if len(t) else 1.0
    batch = report["batch"]
    for j, k in enumerate(names):
        ax = fig.add_subplot(grid[j, 0])
        mm = 1000.0
        ax.fill_between(t, (est[:, j] - std[:, j]) * mm, (est[:, j] + std[:, j]) * mm, color="tab:blue", alpha=0.25,
                        lw=0)
        ax.plot(t, est[:, j] * mm, color="tab:blue", lw=1, label="online estimate ± std")
        ax.step(t, twin[:, j] * mm, where="post", color="tab:red", lw=1.5, label="twin in use")
        ax.plot(t, true[:, j] * mm, color="k", lw=1, ls="--", label="true")
        ax.errorbar([t_end * 1.03], [batch["parameters"][k] * mm], yerr=[batch["std"][k] * mm], fmt="s",
                    color="tab:green", ms=4, capsize=3, label="batch campaign ± std")
        lo = min(np.nanmin(true[:, j]), batch["parameters"][k]) * mm
        hi = max(np.nanmax(true[:, j]), batch["parameters"][k]) * mm
        pad = max(2.0, 0.5 * (hi - lo))
        ax.set_ylim(min(lo - pad, report["twin_initial"][k] * mm - 1), max(hi + pad, report["twin_initial"][k] * mm + 1))
        ax.set_ylabel(f"{k} [mm]")
        for s in report["swaps"]:
            ax.axvline(s["t"], color="tab:red", lw=0.5, alpha=0.5)
        if j == 0:
            ax.set_title(f"{report['robot']}: parameters while the arm works")
            ax.legend(fontsize=7, ncol=2, loc="best")
        if j == n - 1:
            ax.set_xlabel("arm time [s]")
    half = max(n // 2, 1)
    ax = fig.add_subplot(grid[:half, 1])
    visits = [v for v in report["visits"] if v["error_m"] is not None]
    ax.scatter([v["t"] for v in visits], [max(v["error_m"] * 1000, 1e-3) for v in visits],
               c=[v["twin_version"] for v in visits], cmap="viridis", s=18)
    skipped = [v for v in report["visits"] if v["skipped"] is not None]
    if skipped:
        ax.scatter([v["t"] for v in skipped], [1.0] * len(skipped), marker="x", color="tab:gray",
                   label="skipped (the twin in use cannot reach it)")
        ax.legend(fontsize=7)
    wrong = [e for e in report.get("tcp_error_wrong_twin_m", []) if e is not None]
    if wrong:
        ax.scatter([0.0] * len(wrong), [e * 1000 for e in wrong], marker="x", color="tab:red",
                   label="the wrong twin's plans (without correction)")
        ax.legend(fontsize=7)
    ax.set_ylabel("TCP error at targets [mm]")
    ax.set_yscale("log")
    ax.set_title("the true TCP's distance to each target (colour: twin version)")
    ax = fig.add_subplot(grid[half:, 1])
    ax.plot(t, [max(h["twin_tcp_error_m"] * 1000, 1e-3) for h in hist], color="tab:red")
    for s in report["swaps"]:
        ax.axvline(s["t"], color="tab:red", lw=0.5, alpha=0.5)
    ax.set_yscale("log")
    ax.set_ylabel("twin TCP error [mm]")
    ax.set_xlabel("arm time [s]")
    ax.set_title("largest TCP error of the twin in use over free lattice states")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write(out_path, buf.getvalue())
