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
ball).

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


def run_seed(pair, seed, cache):
    trainer = stage1_trainer(pair, seed, cache)
    obs, _, rewards, _, _, next_obs = probe(trainer, PROBE_STEPS, EVAL_SEED + 3, trainer.complex_id)
    encoder, regressor = transition_lookup(trainer)
    X = encoder.encode(obs, next_obs)
    clusterer = regressor.clusterer_
    balls = clusterer.balls_
    Q = clusterer._query(X)                    # in the balls' units
    picked = clusterer.predict_ball(X)
    outside = clusterer._outside_ball(Q, picked)    # as kneighbors(scope="ball_or_global") tests it
    nearest = cKDTree(balls.centers).query(Q, 1)[1]
    other = picked != nearest
    wide = other & ~outside
    result = {"pair": pair, "seed": seed, "transitions": len(rewards), "balls": int(balls.n_balls),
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
             "inside another ball.", "",
             "| seed | balls | outside | other ball | radii: Eq. 16's, nearest | inside another | "
             + " | ".join(f"MAE, {s}" for s in SCOPES) + " |",
             "|---:|---:|---:|---:|---:|---:|" + "---:|" * len(SCOPES)]
    for r in rs:
        cells = [f"{r[s]['mae']:.3f} / {_cell(r[s]['mae_inside_other'], '.3f')}" for s in SCOPES]
        lines.append(f"| {r['seed']} | {r['balls']} | {r['outside']:.2f} | {r['other_ball']:.2f} | "
                     f"{_cell(r['radius_picked'], '.2f')}, {_cell(r['radius_nearest'], '.2f')} | "
                     f"{r['inside_other_ball']:.2f} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    main(__doc__, "wide_ball_lookup", "Where Eq. 16 sends the complex scenario's transitions: "
         "`python benchmarks/wide_ball_lookup.py`", run_seed, report, "doorkey6-r1-ppo", 10)
