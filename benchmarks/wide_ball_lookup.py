"""Where Eq. 16 sends the complex scenario's transitions, and what each scope's r_hat costs there.

Per seed, from rl_transfer's cached stage 1 of ``--pair``, D*'s transitions (s, s' - s) are
segmented as ``reward_lookup="transition"`` segments them (``diagnostics.transition_lookup``)
and the stage 1 policy's exploring probe of the complex scenario (``diagnostics.probe``,
``PROBE_STEPS`` steps) is looked up in it. Reported: the share of the probe's transitions that
lie outside the ball Eq. 16 gives them (beyond its farthest row: "ball_or_global" searches all
rows for those), the share sent to another ball than the one of the nearest centre, the median
radii of Eq. 16's ball and of that nearest ball among those, and the mean absolute
error of r_hat against the true reward by scope, over all transitions and over those that lie
inside a ball other than the nearest centre's (where "ball_or_global" still searches Eq. 16's
ball); each with the regressor's balls split under both readings of the capacity
(``CAPACITY_MODES``), the lookup of the ``gbrl-tcp`` and ``gbrl-tcp-freeze`` rows.

    python benchmarks/wide_ball_lookup.py --pair doorkey6-r1-ppo --cache benchmarks/.cache/rl_transfer
"""

import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rl_transfer import EVAL_SEED
from seed_study import main, stage1_trainer, stored

from gbrl_adapter.diagnostics import PROBE_STEPS, probe, transition_lookup

SCOPES = ("ball", "ball_or_global", "global")
CAPACITY_MODES = ("reject", "freeze")   # the regressor's readings of the capacity (its default first)


def run_seed(pair, seed, cache):
    trainers = {mode: stage1_trainer(pair, seed, cache, ball_capacity_mode=mode) for mode in CAPACITY_MODES}
    first = trainers[CAPACITY_MODES[0]]   # one probe of stage 1's policy, looked up under each reading
    obs, _, rewards, _, _, next_obs = probe(first, PROBE_STEPS, EVAL_SEED + 3, first.complex_id)
    result = {"pair": pair, "seed": seed, "transitions": len(rewards)}
    for mode, trainer in trainers.items():
        result[mode] = lookup_study(*transition_lookup(trainer), obs, next_obs, rewards)
    return result


def lookup_study(encoder, regressor, obs, next_obs, rewards):
    """Where Eq. 16 sends the transitions (obs, next_obs) in the lookup (encoder, regressor),
    and the error of r_hat against their true ``rewards`` by scope."""
    X = encoder.encode(obs, next_obs)
    clusterer = regressor.clusterer_
    balls = clusterer.balls_
    Q = clusterer._query(X)                    # in the balls' units
    picked = clusterer.predict_ball(X)
    outside = clusterer._outside_ball(Q, picked)    # as kneighbors(scope="ball_or_global") tests it
    nearest = cKDTree(balls.centers).query(Q, 1)[1]
    other = picked != nearest
    wide = other & ~outside
    result = {"balls": int(balls.n_balls),
              "outside": float(outside.mean()), "other_ball": float(other.mean()),
              "inside_other_ball": float(wide.mean()),
              "radius_picked": float(np.median(balls.radii[picked[other]])) if other.any() else None,
              "radius_nearest": float(np.median(balls.radii[nearest[other]])) if other.any() else None}
    for scope in SCOPES:
        regressor.set_params(scope=scope)
        error = np.abs(regressor.predict(X) - rewards)
        result[scope] = {"mae": float(error.mean()),
                         "mae_inside_other": float(error[wide].mean()) if wide.any() else None}
    return result


def _cell(value, fmt):
    return "n/a" if value is None else format(value, fmt)


def report(results, pair):
    rs = stored(results, pair)
    if not rs:
        return "no results"
    lines = [f"`{pair}`: the stage 1 policy's exploring probe of the complex scenario "
             f"({min(r['transitions'] for r in rs)}+ transitions a seed) looked up in stage 1's transition "
             "lookup. outside: beyond the farthest row of the ball Eq. 16 gives them; other ball: "
             "Eq. 16's ball is not the nearest centre's (radii: the medians, over those, of Eq. 16's "
             "ball's radius and of the nearest centre's ball's; 0 for a ball of one repeated row); inside another: within Eq. 16's ball, which is not the nearest "
             "centre's. MAE of r_hat against the true reward, over all transitions / over those "
             "inside another ball. capacity: the regressor's balls split under the reject "
             "reading of min_capacity (its default) or the freeze one (`ball_capacity_mode`).", "",
             "| seed | capacity | balls | outside | other ball | radii: Eq. 16's, nearest | inside another | "
             + " | ".join(f"MAE, {s}" for s in SCOPES) + " |",
             "|---:|---|---:|---:|---:|---:|---:|" + "---:|" * len(SCOPES)]
    for r in rs:
        for mode in CAPACITY_MODES:
            m = r[mode]
            cells = [f"{m[s]['mae']:.3f} / {_cell(m[s]['mae_inside_other'], '.3f')}" for s in SCOPES]
            lines.append(f"| {r['seed']} | {mode} | {m['balls']} | {m['outside']:.2f} | "
                         f"{m['other_ball']:.2f} | {_cell(m['radius_picked'], '.2f')}, "
                         f"{_cell(m['radius_nearest'], '.2f')} | {m['inside_other_ball']:.2f} | "
                         + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    main(__doc__, "wide_ball_lookup", "Where Eq. 16 sends the complex scenario's transitions: "
         "`python benchmarks/wide_ball_lookup.py`", run_seed, report, "doorkey6-r1-ppo", 10)
