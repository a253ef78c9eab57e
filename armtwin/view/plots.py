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
