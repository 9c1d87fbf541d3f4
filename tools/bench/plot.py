"""Figures of a bench result: success rate (Wilson 95 %) and SPL per arena and policy."""

from __future__ import annotations

import os


def plot_bench(result: dict, directory) -> list[str]:
    """Write one PNG per protocol into ``directory``; returns the paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(directory, exist_ok=True)
    paths = []
    for protocol in sorted({r["protocol"] for r in result["rows"]}):
        rows = [r for r in result["rows"] if r["protocol"] == protocol]
        arenas = sorted({r["arena"] for r in rows})
        policies = sorted({r["policy"] for r in rows})
        fig, axes = plt.subplots(2, 1, figsize=(max(6, 1.6 * len(arenas) * len(policies) / 3), 7), sharex=True)
        width = 0.8 / max(1, len(policies))
        colours = plt.get_cmap("tab10").colors  # past ten policies the colours come again, hatched
        for k, policy in enumerate(policies):
            xs, succ, err, spl, spl_err = [], [], [[], []], [], []
            for i, arena in enumerate(arenas):
                row = next((r for r in rows if r["arena"] == arena and r["policy"] == policy), None)
                if row is None:
                    continue
                xs.append(i + (k - (len(policies) - 1) / 2) * width)
                succ.append(row["success"])
                err[0].append(max(0.0, row["success"] - row["success_ci"][0]))
                err[1].append(max(0.0, row["success_ci"][1] - row["success"]))
                spl.append(row["spl"][0])
                spl_err.append(0.0 if row["spl"][1] != row["spl"][1] else max(0.0, row["spl"][1]))
            look = dict(color=colours[k % len(colours)], hatch="///" if k >= len(colours) else None, label=policy)
            axes[0].bar(xs, succ, width, yerr=err, capsize=2, **look)
            axes[1].bar(xs, spl, width, yerr=spl_err, capsize=2, **look)
        axes[0].set_ylabel("success (Wilson 95 %)")
        axes[1].set_ylabel("SPL (mean, 95 %)")
        for ax in axes:
            ax.set_ylim(0, 1.05)
            ax.grid(axis="y", alpha=0.3)
        axes[1].set_xticks(range(len(arenas)), arenas)
        axes[0].legend(ncol=min(6, len(policies)), fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0))
        fig.suptitle(f"{protocol} goal(s), {result['settings']['seeds']} seeds, "
                     f"{result['settings']['learn_steps']} learning steps")
        fig.tight_layout()
        path = os.path.join(directory, f"bench_{protocol}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
