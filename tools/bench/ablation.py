"""The option tables of ``docs/algorithm.md``: each option of ``graph`` and of ``somq`` reverted alone,
the reward ablations of ``somq``, and readings of ``paper``.

``python -m khepera.tools.bench.ablation --seeds 10`` runs the fixed-goal protocol
on paper, open and wall for every variant and prints one line per variant:
success and SPL per arena (and test-phase contacts). ``--table somq`` runs the
somq rows only; ``--arenas`` takes names or arena files (e.g. a trap arena).
"""

from __future__ import annotations

import json

import click

from khepera.services.somq.config import GRAPH, PAPER, SOMQ, SOMQ_SHUFFLED, SOMQ_ZERO, WHEEL_PROTOTYPES, variant

from khepera.tools.bench.bench import bench

WITHOUT = {  # graph with one option set back to the paper's reading (+: an alternative tried instead)
    "-growth (fixed 16x16 Kohonen map)": dict(growth="none", eta_schedule="fixed", neighbourhood="von_neumann"),
    "-visit-eta (fixed eta 0.34)": dict(eta_schedule="fixed"),
    "+novelty waypoints instead of a_rand": dict(exploration="novelty", explore_hold=60, waypoint_avoids=3),
    "+uniform waypoints instead of a_rand": dict(exploration="waypoints", explore_hold=60, waypoint_avoids=3),
    "-caution (avoid only when near)": dict(caution_turn=0.0, caution_sum=-99.0, avoid_hold=0),
    "-repulsion": dict(repulsion=0.0),
    "-avoid-in-test": dict(avoid_in_test=False),
    "-replay (online Q rule, a = Wa)": dict(planning="none", test_action="wa", weight_q=1.0),
    "-steering (replay, a = Wa)": dict(test_action="wa", weight_q=1.0),
    "-route-penalty": dict(near_penalty=0.0),
    "-unknown-cost (3x)": dict(unknown_factor=3.0),
    "-chord (plain lookahead)": dict(chord_tolerance=1.0),
    "-selection (paper's d_j)": dict(weight_d=1.0, weight_g=1.0, weight_q=1.0),
}

SOMQ_WITHOUT = {  # somq with one option reverted (+: an alternative tried instead)
    "-directions (wheel-speed prototypes, (p, d) neurons)": dict(
        action_space="wheels", proto_actions=WHEEL_PROTOTYPES, weight_d=1.0, action_noise=0.1),
    "-optimism (untried worth a constant)": dict(optimism="constant"),
    "-utility exploration (reward-free novelty values)": dict(explore="novelty", optimism="constant"),
    "-avoidance stretches as samples (folded into the segment before)": dict(avoid_segments=False),
    "-probe selection (the nearest neuron's best)": dict(selection="nearest"),
    "-shaping (terminal reward and costs only)": dict(shaping="none"),
    "-potential at the neurons (at the poses)": dict(potential_at="pose"),
    "-step cost 0.5 (0.1)": dict(step_cost=0.1),
    "-avoidance cost": dict(avoid_cost=0.0),
    "+start-goal alternation (task_home)": dict(learn_goals="task_home"),
    "+start-goal alternation, the start given up after 250 steps": dict(learn_goals="task_home", home_patience=250),
    "-intra-segment samples": dict(intra_segment=False),
    "-Wa pull and action noise": dict(wa_rate=0.0, action_noise=0.0),
    "-replay (online TD rule only)": dict(replay=False),
    "-long horizon (gamma 0.98)": dict(gamma=0.98),
    "-early avoidance (near only)": dict(caution_turn=0.0, caution_sum=-99.0, avoid_hold=0),
    "-hold 30 steps (12)": dict(hold_steps=12),
    "+hold 20 steps": dict(hold_steps=20),
    "+probe on the return (Wq + Phi)": dict(probe_return=True),
    "-optimism at test for a goal off the map (tried directions only)": dict(test_untried=0.0),
    "-sensed walls in the optimism and the probe (straight line, every neuron)": dict(freespace=False),
    "-probe among the neurons no sensed wall hides (every neuron)": dict(freespace_probe=False),
    "+explore by the paper's a_rand": dict(explore="random"),
    "+test hold 4 steps": dict(test_hold=4),
    "+online TD rule in the test phase": dict(test_td=True),
    "-top speed at test (the learning phase's 0.6)": dict(test_speed=0.0),
    "-optimism for a goal never reached nor pursued (the neuron gate only)": dict(untried_unreached=False),
    "-runs through the goal end there (the optimism overshoots)": dict(through_goal=False),
    "-long test horizon (the test replays at the learning phase's gamma 0.995)": dict(test_gamma=0.0),
    "-no segments from inside the goal circle (the replay keeps them)": dict(skip_inside=False),
    "-the test's own segments (the test only reads the learning phase's)": dict(test_store=False),
    "-R-max replay for a goal never reached (the optimism in the act only)": dict(untried_replay=False),
}
SHUFFLED_WITHOUT = {  # the shuffle ablation with one of its controls reverted
    "-optimism permuted (the ablation keeps the goal prior of the optimism)": dict(shuffle_optimism=False),
}

PAPER_READINGS = {
    "paper: threshold in normalised units": dict(threshold_unit="normalised"),
    "paper: threshold in metres": dict(threshold_unit="m"),
    "paper: update the performed (s, a) neuron": dict(update_target="performed"),
    "paper: 8 neighbours": dict(neighbourhood="moore"),
    "paper: progress reward": dict(reward="progress"),
}


def somq_variants() -> dict:
    out = {"somq": SOMQ, "somq-shuffled": SOMQ_SHUFFLED, "somq-zero": SOMQ_ZERO}
    out.update({f"somq{k}": variant(SOMQ, f"somq{k}", **v) for k, v in SOMQ_WITHOUT.items()})
    out.update({f"somq-shuffled{k}": variant(SOMQ_SHUFFLED, f"somq-shuffled{k}", **v)
                for k, v in SHUFFLED_WITHOUT.items()})
    return out


def variants(table: str = "all") -> dict:
    out = {}
    if table in ("all", "graph"):
        out = {"paper": PAPER, "graph": GRAPH}
        out.update({k: variant(GRAPH, f"graph{k}", **v) for k, v in WITHOUT.items()})
        out.update({k: variant(PAPER, k, **v) for k, v in PAPER_READINGS.items()})
    if table in ("all", "somq"):
        out.update(somq_variants())
    return out


def ablation(seeds: int = 10, arenas=("paper", "open", "wall"), jobs: int = 1, only=None,
             table: str = "all") -> list[dict]:
    chosen = {k: v for k, v in variants(table).items() if not only or k in only}
    result = bench(list(arenas), [], seeds=seeds, baselines=False, changing_goals=False, jobs=jobs,
                   variants=chosen, goal_dependence=False)
    lines = []
    for name in chosen:
        line = {"variant": name}
        for r in result["rows"]:
            if r["policy"] == name:
                line[r["arena"]] = {"success": r["success"], "spl": r["spl"][0],
                                    "runs_with_contact": r["runs_with_contact"], "n": r["n"]}
        lines.append(line)
    return lines


def format_lines(lines, arenas=("paper", "open", "wall")) -> str:
    head = "| option | " + " | ".join(f"{a}: success / SPL / runs with contact" for a in arenas) + " |"
    out = [head, "|" + "---|" * (len(arenas) + 1)]
    for line in lines:
        cells = []
        for a in arenas:
            c = line.get(a)
            cells.append("-" if c is None else f"{100 * c['success']:.0f}% / {c['spl']:.2f} / "
                                               f"{c['runs_with_contact']}/{c['n']}")
        out.append(f"| {line['variant']} | " + " | ".join(cells) + " |")
    return "\n".join(out)


@click.command("bench-ablation")
@click.option("--seeds", default=10, show_default=True)
@click.option("--jobs", default=1, show_default=True)
@click.option("--table", type=click.Choice(["all", "graph", "somq"]), default="all", show_default=True)
@click.option("--arenas", default="paper,open,wall", show_default=True, help="comma-separated names or files")
@click.option("--json", "json_out", default=None)
def main(seeds, jobs, table, arenas, json_out):
    """Leave-one-out tables of the graph and somq configurations' options (fixed goal)."""
    names = tuple(a.strip() for a in arenas.split(",") if a.strip())
    lines = ablation(seeds, arenas=names, jobs=jobs, table=table)
    click.echo(format_lines(lines, names))
    if json_out:
        with open(json_out, "w") as f:
            json.dump(lines, f, indent=1)


if __name__ == "__main__":  # pragma: no cover
    main()
