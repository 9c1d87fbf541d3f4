"""Configurations of the SOM-Q learner: every reading of the paper is a named option.

``paper`` is the literal reading of sections 5-6. ``graph`` is an
experience-graph planner on a growing SOM: the map is a topological map of
the visited positions, a shortest-path backup over the experienced
transitions writes its utilities, and pursuit steering along that route
plus the reactive layer decide the action; it uses no reward. Each option's reason and
measured effect is in ``docs/algorithm.md``.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, replace
from typing import Literal, get_args, get_origin, get_type_hints



@dataclass(frozen=True)
class SomQConfig:
    name: str = "paper"
    rows: int = 16  # map height [neurons]
    cols: int = 16  # map width [neurons]
    # evaluation function d_j = sum_c w_c (x_c - W_c)^2 over p, d, g and (1 - Wq)
    weight_p: float = 1.0
    weight_d: float = 1.0
    weight_g: float = 1.0
    weight_q: float = 1.0
    # Kohonen update of Wp, Wd, Wg, Wa
    eta_winner: float = 0.34
    eta_neighbour: float = 0.30
    eta_schedule: Literal["fixed", "visits"] = "fixed"  # visits: eta / (1 + visits), floored at eta_min (a running mean)
    eta_min: float = 0.02
    neighbourhood: Literal["von_neumann", "moore", "none"] = "von_neumann"  # grid neighbours at distance 1 (4) or the 8 around, or none
    update_target: Literal["probe", "performed"] = "probe"  # neuron updated: the probe's winner or the one nearest the performed (s, a)
    growth: Literal["none", "rce"] = "none"  # rce: recruit a free neuron when the winner is farther than grow_radius
    grow_radius: float = 0.02  # [m] position distance that recruits a neuron (growth = rce)
    # Q-learning rule of Wq
    beta: float = 0.6
    gamma: float = 0.4
    q_neighbours: bool = True  # Wq of the neighbours follows the Q rule too (Fig. 3c)
    # reinforcement
    reward: Literal["sign", "progress"] = "sign"  # sign: -1 if the Manhattan distance grows by more than the threshold, else +1
    reward_threshold: float = 0.02
    threshold_unit: Literal["mm", "m", "normalised"] = "mm"  # unit of the threshold and the distances it is compared with
    # actions (normalised wheel speeds: 1.0 = wheel_scale Khepera units)
    a_low: float = -0.2
    a_high: float = 0.6
    wheel_scale: float = 10.0  # [Khepera speed units] per normalised unit
    wheel_limit: int = 10  # [Khepera speed units]
    exploration: Literal["uniform", "waypoints", "novelty"] = "uniform"  # uniform: a_rand per wheel per step; waypoints: steer to random points
    explore_hold: int = 120  # [steps] longest pursuit of one exploration waypoint
    explore_candidates: int = 8  # novelty: random points drawn, the farthest from every neuron is chosen
    avoid_in_test: bool = False  # obstacle avoidance also takes over in the test phase
    caution_turn: float = 0.0  # [wheel units] avoidance turning |l - r| at least this also takes over (0: off)
    caution_sum: float = -99.0  # [wheel units] avoidance forward l + r at most this also takes over
    caution_ignores_spin: bool = False  # a pure spin (l = -r) of the avoidance vehicle is not caution
    avoid_hold: int = 0  # [steps] avoidance keeps control this long after the obstacle was last sensed
    repulsion: float = 0.0  # gain on the avoidance vehicle's deviation from avoid_cruise, added to steering
    avoid_cruise: float = 5.0  # [wheel units] the avoidance vehicle's output with nothing in sight
    obstacle_signal: Literal["near", "avoiding", "repulsion"] = "near"  # per-visit obstacle measure: near flag, avoidance in control, or repulsion
    signal_scale: float = 12.0  # [wheel units] repulsion |l - c| + |r - c| counted as a full obstacle signal
    waypoint_avoids: int = 0  # exploration: a new waypoint after this many avoidance takeovers (0: never)
    # replay over the stored transitions (planning = replay)
    planning: Literal["none", "replay"] = "none"
    test_action: Literal["wa", "successor"] = "wa"  # wa: the winner's stored action; successor: steer to the best next neuron
    gamma_plan: float = 0.98  # discount per step_length of route [1]
    step_length: float = 0.004  # [m] route length counted as one step by gamma_plan
    goal_radius: float = 0.03  # [m] a neuron this close to the goal links to it directly
    unknown_factor: float = 10.0  # cost multiplier of a straight move over unexplored ground
    near_penalty: float = 2.0  # extra cost of entering a neuron where obstacles were near [per rate]
    lookahead: float = 0.04  # [m] steer at the route point this far ahead
    chord_tolerance: float = 1.0  # [m] ... if the straight line there stays this close to the route
    steer_speed: float = 0.6  # normalised forward speed of steering
    steer_gain: float = 1.2  # [normalised wheel / rad]
    steer_power: float = 2.0  # test phase: forward speed scales with cos(heading error) ** steer_power
    # ---- the somq learner (rule = "td", services/somq/td.py and somq_rl.py); unused by paper and graph
    rule: Literal["paper", "td"] = "paper"  # td: utilities from a TD rule on segments + replay, test action = Wa of the best prototype
    action_space: Literal["wheels", "heading", "goal_heading"] = "wheels"  # heading: a prototype's Wa is a direction of travel (unit 2-vector, odometry frame), driven by pursuit steering along it; goal_heading: the same in the frame of the bearing to the pursued goal ((1, 0): toward it)
    heading_speed: float = 0.6  # action_space = heading: normalised forward speed along the direction
    test_speed: float = 0.0  # action_space = heading, test phase: this forward speed instead (0: heading_speed)
    heading_gain: float = 1.2  # action_space = heading: normalised turn per rad of heading error
    heading_power: float = 2.0  # action_space = heading: forward speed falls as cos(heading error) ** this (turn in place beyond 90 deg)
    proto_actions: tuple = ((0.6, 0.6), (0.3, 0.6), (0.6, 0.3), (-0.4, 0.4), (0.4, -0.4))  # initial Wa prototypes
    heading_radius: float = 0.77  # direction chord (2 sin 22.5 deg) that, with grow_radius, recruits a neuron
    step_cost: float = 0.5  # reward per step (negative): shorter routes are worth more
    avoid_cost: float = 0.5  # extra negative reward per step under obstacle avoidance (IR): routes off walls
    goal_reward: float = 10.0  # terminal reward when a segment ends within goal_radius of the goal
    potential_at: Literal["neuron", "pose"] = "neuron"  # where replay takes Phi: the segment's start and end neurons, or its "pose"s
    shaping: Literal["potential", "none"] = "potential"  # potential: + gamma Phi(s') - Phi(s), Phi = -distance / step_length (Ng 1999)
    top_step: float = 0.0048  # [m] the fastest prototype's step: optimistic values assume this speed
    optimism: Literal["straight", "heading", "constant"] = "heading"  # untried: drive its own Wa for hold_steps (kinematics), then straight; or "straight"
    metres_per_unit: float = 0.008  # [m / step] per normalised wheel unit (0.1 s, 10 units, 0.08 mm / pulse)
    wheel_base: float = 0.053  # [m] the robot's own geometry, as its odometry uses it
    through_goal: bool = False  # optimism = heading, directions: a run that enters the goal circle ends there (terminal), not overshooting it
    test_lcb: float = 0.0  # test: a prototype's utility minus this / sqrt(its samples) (a lower confidence bound; 0: off)
    optimism_speed: float = 1.0  # untried prototypes are valued as a straight run at this fraction of top_step
    optimism_value: float = 0.0  # optimism = constant: an untried prototype's utility, the same everywhere, any goal
    explore: Literal["utility", "novelty", "random"] = "utility"  # learning: choose by the task utilities; "novelty": by reward-free exploration values; "random": the paper's a_rand every step, each segment a sample of the prototype nearest what it did
    explore_value: float = 1.0  # explore = novelty: an untried prototype's exploration value (R-max style)
    explore_steps: int = 0  # explore = novelty: only for the first this many learning steps, then utility (0: all)
    explore_mix: float = 1.0  # explore = novelty: probability that a decision uses the novelty values
    explore_gamma: float = 0.98  # explore = novelty: discount per step of the exploration values
    frontier: float = 0.0  # explore = novelty: an untried pair is worth explore_value x (distance of its predicted end from the map's neurons / (frontier x grow_radius)), clipped to [frontier_floor, 1]; 0: off
    frontier_floor: float = 0.2  # frontier: the least an untried pair is worth (as a fraction of explore_value)
    count_bonus: float = 0.0  # learning: + count_bonus / sqrt(1 + tries) on a prototype's utility (0: off)
    reward_ablation: Literal["none", "shuffle", "zero"] = "none"  # shuffle: rewards permuted across segments; zero: reward 0 (terminal included)
    shuffle_seed: int = 12345  # seed of the shuffle ablation's permutation
    shuffle_optimism: bool = True  # reward_ablation = shuffle: the optimistic values of untried pairs are permuted too
    shuffle_flat: bool = False  # ... and replaced by their mean over the pairs in use instead: their spread lost too
    # (a control, docs/algorithm.md 10.5 "The learning goal moved")
    shuffle_centre: bool = False  # shuffle: the permuted rewards minus their mean (a control for the mean's effect)
    q_kernel: float = 0.0  # replay: a segment also updates neurons within this (p, d) distance (0: the nearest only)
    kernel_support: float = 0.3  # q_kernel: a pair with less total weight counts as untried
    replay: bool = True  # Dyna-style sweeps of the TD rule over the stored segments (False: the online rule only)
    backup: Literal["max", "mean"] = "max"  # replay: a successor neuron is worth the max (Q-learning) or the mean of its utilities
    replay_every: int = 50  # [steps] learning steps between replays of the stored segments
    replay_sweeps: int = 300  # most sweeps of one replay
    replay_tol: float = 1e-3  # a replay stops when no utility changes more than this
    learn_goals: Literal["task", "task_home"] = "task_home"  # task_home: after reaching the goal, pursue the start, then the goal again (the segments are relabelled for the pursued goal either way)
    home_patience: int = 0  # [steps] task_home: the start is given up for the goal again after this many steps without reaching it (0: never)
    epsilon: float = 0.1  # learning: a random prototype with this probability
    action_noise: float = 0.1  # learning: Gaussian noise (normalised wheel units) on the performed action
    hold_steps: int = 12  # a segment ends when the winner changes or after this many steps
    avoid_segments: bool = False  # avoidance stretches stored as samples of the nearest prototype (not folded)
    label_performed: float = 0.0  # [m] a chosen direction's segment that moved at least this far is a sample of the prototype nearest the direction it really went (0: of the chosen one)
    fold_steps: int = 40  # ... or, while obstacle avoidance holds it open, after this many
    wa_rate: float = 0.2  # Kohonen rate pulling a prototype's Wa toward a performed action with positive TD error
    buffer: int = 6000  # stored segments (a ring buffer beyond)
    intra_segment: bool = True  # also store each later start of a held action (intra-option samples)
    trust_length: float = 1.5  # [m] replay weight exp(-odometry path length before the segment / this): 0 = off
    imagine_weight: float = 0.1  # dyna_model: replay weight of an imagined segment
    dyna_model: bool = False  # replay also imagines each untried prototype with a learned motion model
    model_min: int = 3  # dyna_model: clean segments of a prototype needed before it is imagined
    imagine_near: float = 0.0  # dyna_model: only from neurons whose avoidance rate is at most this
    test_caution: bool = True  # test: the early (caution) avoidance too; False: only when near (and the hold)
    test_frontier: bool = False  # test: the replay keeps untried pairs at their initial utility in the successors' max (the act still picks a tried prototype)
    freespace: bool = False  # learning: the optimism's runs stop before the walls the IR has sensed and go around them to the goal; the robot's own cells count as free (services/somq/freespace.py)
    freespace_cell: float = 0.02  # [m] the sensed-wall grid's cell
    freespace_inflate: float = 0.02  # [m] cells this close to a sensed surface are blocked (the robot's radius is 0.0275)
    test_walls: bool = False  # test, with freespace: the optimism's runs stop at sensed walls and go round them as in learning
    freespace_probe: bool = False  # test, with freespace: the probe picks among the neurons no sensed wall hides from the robot
    freespace_every: int = 10  # [steps] the distances follow the sensed walls this often (each update is a new distance grid)
    freespace_level: float = 250.0  # [IR units] a reading at least this high marks a surface (about 33 mm)
    test_untried: float = 0.0  # test: when the goal lies farther than this many grow_radius from every experienced neuron, untried prototypes count at their optimistic value (0: never)
    untried_unreached: bool = False  # test_untried: also when no stored segment ended within goal_radius of the test goal and learning never pursued it
    test_store: bool = False  # test: the choices are stored as segments and replayed with the rest (the test's own experience)
    untried_replay: bool = False  # test, where test_untried counts untried prototypes: the replay also lets their optimism into the successors' max (R-max planning toward a goal the experience never reached)
    test_td: bool = False  # test: segments and the online TD rule go on (a loop loses value through its reward)
    test_horizon: int = 0  # test: the replay starts from the initial utilities and runs this many sweeps (an H-segment lookahead; 0: converged from the learning values)
    test_hold: int = 0  # test: a selected Wa is kept this many steps (unless avoidance takes over); 0/1: off
    skip_inside: bool = False  # replay: segments that start within goal_radius of the replayed goal are left out
    test_gamma: float = 0.0  # test: the replay's discount for the test goal (0: gamma, the learning phase's)
    test_noise: float = 0.0  # test: Gaussian noise on Wa (the paper's random component), breaks dithering loops
    selection: Literal["nearest", "soft", "probe"] = "nearest"  # test: the nearest experienced neuron's best prototype, or soft over soft_k
    probe_q: float = 1.0  # selection = probe: weight of (1 - q)^2 (q: utility scaled to [0, 1] over the map)
    probe_return: bool = False  # selection = probe: q is the estimated return, the shaped utility plus the potential Phi at the neuron (shaping lowers every utility of a state by Phi(s), so the shaped ones favour neurons far from the goal)
    soft_k: int = 4  # selection = soft: neurons blended
    soft_temp: float = 1.0  # selection = soft: weight exp(-d / soft_temp), d in recruitment radii squared

    def __post_init__(self):
        for field, allowed in CHOICES.items():
            if getattr(self, field) not in allowed:
                raise ValueError(f"SomQConfig.{field} = {getattr(self, field)!r}: expected one of {allowed}")
        # a map file's JSON header gives lists: keep the options hashable and equal to the original
        object.__setattr__(self, "proto_actions", tuple(tuple(float(v) for v in a) for a in self.proto_actions))
        if self.rows < 1 or self.cols < 1:
            raise ValueError("SomQConfig: the map needs at least one neuron")

    @property
    def size(self) -> int:
        return self.rows * self.cols

    def to_dict(self) -> dict:
        return asdict(self)

    def fingerprint(self) -> str:
        """Stable hash of every option (stored in saved maps)."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


# the options that take one of a few strings: their Literal types, as {field: allowed values}
CHOICES = {name: get_args(t) for name, t in get_type_hints(SomQConfig).items() if get_origin(t) is Literal}


PAPER = SomQConfig()

GRAPH = replace(
    PAPER, name="graph",
    # the map: a growing position map (RCE-like), running-mean updates, no grid neighbourhood
    weight_d=0.0, weight_g=0.0, weight_q=0.0, eta_schedule="visits", neighbourhood="none", growth="rce",
    # exploration: the paper's a_rand, plus a repulsion field and early avoidance (caution) with a hold
    exploration="uniform", repulsion=0.5, caution_turn=4.0, caution_sum=2.0, avoid_hold=4, avoid_in_test=True,
    # utilities: replay (value backup) over the experienced transitions, routes away from obstacles
    planning="replay", obstacle_signal="repulsion", near_penalty=5.0,
    test_action="successor", lookahead=0.06, chord_tolerance=0.005,
)

DIRECTIONS = tuple((round(math.cos(k * math.pi / 4), 4) + 0.0, round(math.sin(k * math.pi / 4), 4) + 0.0) for k in range(8))
WHEEL_PROTOTYPES = SomQConfig.proto_actions  # the wheel-speed prototypes (action_space = "wheels")

SOMQ = replace(
    PAPER, name="somq", rule="td",
    # the map: neurons recruited where the robot goes (position only: the action is a direction of travel, so
    # the robot's heading is not part of the situation), running-mean Kohonen moves
    growth="rce", grow_radius=0.03, eta_schedule="visits", neighbourhood="none", weight_d=0.0,
    # the TD rule: a long horizon so a detour is worth more than staying in a dead end
    gamma=0.995, beta=0.5, step_length=0.004, goal_radius=0.025,
    # early, held avoidance as for graph (the paper's near fires only at contact in this simulator)
    caution_turn=4.0, caution_sum=2.0, avoid_hold=4, avoid_in_test=True,
    # actions: 8 directions of travel (Wa, a unit vector in the odometry frame), held by a heading controller;
    # the avoidance vehicle's stretches are samples of the direction it really went (not folded)
    action_space="heading", proto_actions=DIRECTIONS, action_noise=0.3, avoid_segments=True,
    # a direction is held until the winner changes or for 30 steps: the robot first turns toward it, and with a
    # 12-step hold many segments ended in the neuron they began in (a turn in place, stored as a self-transition)
    hold_steps=30,
    # exploration: epsilon-greedy on the utilities; an untried direction is worth the return the robot's own
    # reward gives a run along it and then straight to the goal (R-max style optimism); the shuffle ablation
    # permutes these values as it permutes the rewards, the zero ablation zeroes them
    explore="utility", optimism="heading",
    # ... and a run that enters the goal circle ends there, as a segment does (without it the optimism of a direction
    # toward a goal closer than one 30-step run was the overshoot and the run back, below the true return, so it was
    # no upper bound near the goal; measured neutral: seeds 50-99 248 of 300 both, seeds 10-49 202 of 240 against
    # 204, held-out goals 254 of 400 against 251)
    through_goal=True,
    # learning pursues the task goal only (the stored segments are still relabelled for any other goal): pursuing
    # the start after each reach (task_home) cost more than it gave, as the start corner, 4 cm from two walls the
    # caution keeps the robot away from, often held the rest of the learning phase (seeds 10-99: 369 successes of
    # 540 against 330, and 354 with the start given up after 250 steps)
    learn_goals="task",
    # test: the paper's probe (p, d, g, q = 1): nearness traded against the neuron's utility
    selection="probe", probe_q=3.0,
    # test: the chosen direction is driven at the robot's top normalised speed (10 Khepera units, 8 mm a step)
    # instead of the learning phase's 0.6, so a learned route through a trap fits in the 300 test steps (seeds
    # 50-99: 248 of 300 against 243; seeds 10-49: 204 of 240 against 185; contacts do not rise)
    test_speed=1.0,
    # test: the test goal's utilities are replayed with a longer horizon (2000 steps against the learning phase's 200):
    # at 0.995 a route out of a trap, much of it under the avoidance, was worth less than staying put (a turn the
    # avoidance cuts short is a self-transition, worth the loop's -100 unshaped; north round u_trap's arm -102.6), so
    # the greedy choice stayed; the learning phase keeps 0.995 (a longer one there lost: 0.998 / 0.999 gave 235 / 245
    # of 300 against 248). Trap arenas, seeds 0-199: 479 of 600 against 459; seeds 50-139, six arenas: 429 of 660
    # against 416; held-out goals, seeds 50-99: 328 of 400 against 325 (docs/algorithm.md 10.6)
    test_gamma=0.9995,
    # the replay leaves out, for each goal, the segments that start inside its circle: a terminal state has no
    # decisions. Such a sample (one step from the circle's edge) outranked the way in from the rest of its neuron
    # (open, held-out goal, seed 58: "north-west" from one 1-step sample at 18.0 over "east", 24 samples at 15.8, and
    # the robot circled 300 steps 5-10 cm from the goal). Seeds 50-169, not the bench's: held-out goals 744 of 1200
    # against 733 (the robot's own stop 664 against 624); fixed goal, seeds 50-149, 455 of 500 against 444 (stop 378
    # against 345) (docs/algorithm.md 10.6)
    skip_inside=True,
    # test, a goal off the map (no experienced neuron within 2 recruitment radii, as held-out goals often are):
    # untried directions count at their optimistic value too, so the robot can leave the map toward the goal
    test_untried=2.0,
    # ... and when no stored segment ended at the test goal and the learning never pursued it (a held-out goal the
    # robot passed by): its relabelled utilities are all "never arrive" (seeds 50-99: 251 of 400 held-out legs
    # against 222; seeds 10-49: 191 of 320 against 164; a pursued goal, as every fixed goal, is untouched)
    untried_unreached=True,
    # the walls the IR has sensed: the optimism's runs stop at them and go round them to the goal (unknown space
    # counts as free), in learning only; at test the probe picks among the neurons no sensed wall hides
    freespace=True, freespace_probe=True,
    # test: the robot goes on learning from its own test leg: each choice, held until it changes, is a segment
    # replayed with the rest by the same TD rule (a loop between two neurons whose best directions point at each
    # other loses value, and the robot turns elsewhere: open, held-out goal, seed 28); each leg starts from the
    # learning phase's segments. And where the untried directions count (a goal off the map or never reached),
    # the test goal's replay lets their optimism into the successors' max (R-max), so a tried direction is worth
    # the optimism it leads to. Seeds 50-199, not the bench's: held-out goals 998 of 1200 against 967 (+76 / -45
    # legs, p = 0.006); fixed goal (the R-max part is idle there), 489 of 550 against 479 (+21 / -11); the
    # shuffled ablation gains on u_trap too (16 of 50 against 10, seeds 50-99) (docs/algorithm.md 10.6)
    test_store=True, untried_replay=True,
)
SOMQ_SHUFFLED = replace(SOMQ, name="somq-shuffled", reward_ablation="shuffle")
SOMQ_ZERO = replace(SOMQ, name="somq-zero", reward_ablation="zero")
# the first somq default (docs/algorithm.md 10.1-10.4): wheel-speed prototypes at (p, d) neurons, reward-free
# novelty exploration; not registered, kept for the tests of its rules and for comparison
FIRST_SOMQ = replace(SOMQ, name="somq-first", action_space="wheels", proto_actions=WHEEL_PROTOTYPES, weight_d=1.0,
                     action_noise=0.1, avoid_segments=False, explore="novelty", optimism="constant",
                     selection="nearest", hold_steps=12, test_untried=0.0, freespace=False, freespace_probe=False,
                     learn_goals="task_home")

CONFIGS: dict[str, SomQConfig] = {c.name: c for c in (PAPER, GRAPH, SOMQ, SOMQ_SHUFFLED, SOMQ_ZERO)}


def decides(config: SomQConfig) -> str:
    """One line: what decides the test-phase action of this configuration (the demo prints it)."""
    if config.rule == "td":
        ablation = {"none": "", "shuffle": " (rewards shuffled across segments: an ablation)",
                    "zero": " (reward 0: an ablation)"}[config.reward_ablation]
        picked = {"probe": "the neuron the probe (p, d, g, q = 1) picks", "soft": "the neurons nearest the robot",
                  "nearest": "the neuron nearest the robot's (p, d)"}[config.selection]
        if config.selection == "probe" and config.freespace and config.freespace_probe:
            picked += " among those no sensed wall hides"
        action = ("the direction of travel Wa (held by a heading controller)" if config.action_space != "wheels"
                  else "the wheel speeds Wa")
        off_map = ("; for a goal off the map" + (" or never reached nor pursued" if config.untried_unreached else "")
                   + ", untried prototypes count at their optimistic value"
                   + (" (in the replay too)" if config.untried_replay else "") if config.test_untried > 0 else "")
        own = " (the test leg's own included)" if config.test_store else ""
        return (f"{action} of the best TD-learned prototype of {picked}, utilities from "
                f"TD replay of the robot's own segments{own}{ablation}{off_map}; Braitenberg avoidance when an obstacle "
                f"is near")
    if config.test_action == "successor":
        return ("pursuit steering along a shortest path over the experienced transitions (no reward), "
                "plus the reactive avoidance layer")
    return "Wa of the winner of the probe (p, d, g, q = 1), utilities from the paper's online Q rule"


def variant(base: SomQConfig, name: str, **changes) -> SomQConfig:
    """A named copy of ``base`` with some options changed (for ablations)."""
    return replace(base, name=name, **changes)
