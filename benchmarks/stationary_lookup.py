"""What the transition lookup (``reward_lookup="transition"``) pays D*'s own stationary
transitions (s' = s: a move into a wall, reward -0.01), by the scope of Eq. 15's neighbours.

Per seed, from rl_transfer's cached stage 1 of ``--pair``, the transitions of D* (s, s' - s)
are segmented as stage 2 segments them (the row's ball settings, ``fit_transitions``) and their
stationary ones looked up again, in each scope: "ball" (Eq. 16: the k nearest inside the ball
of the smallest ratio |z - c| / u, the paper's), "cluster" (inside that ball's cluster) and
"global" (plain kNN). Reported: the mean r_hat and r_hat minus the neighbours' spread (what
``reward_penalty=1`` pays), the share paid above 0, and for "ball" how often Eq. 16 picks the
ball that holds the transition and the radius of the balls it picks against the median ball's.

    python benchmarks/stationary_lookup.py --cache benchmarks/.cache/rl_transfer
"""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from seed_study import main, stage1_trainer, stored

SCOPES = ("ball", "cluster", "global")


def run_seed(pair, seed, cache):
    trainer = stage1_trainer(pair, seed, cache, reward_lookup="transition")
    n = trainer.stage1_size
    trainer.fit_transitions(n)
    approximator = trainer.approximator
    regressor = approximator.reward_regressor
    data = {key: value[:n] for key, value in trainer.dstar.arrays().items()}
    stationary = np.all(data["next_obs"] == data["obs"], axis=1)
    queries = approximator.transition_encoder.encode(data["obs"][stationary], data["next_obs"][stationary])
    result = {"pair": pair, "seed": seed, "samples": n, "stationary": int(stationary.sum()),
              "stationary_reward": float(data["rewards"][stationary].mean()) if stationary.any() else None}
    for scope in SCOPES:
        regressor.set_params(scope=scope)
        r_hat, spread = regressor.predict(queries, return_std=True)
        result[scope] = {"r_hat": float(r_hat.mean()), "penalised": float((r_hat - spread).mean()),
                         "paid_above_0": float((r_hat > 0).mean())}
    balls = regressor.clusterer_.balls_
    picked = regressor.clusterer_.predict_ball(queries)
    holder = balls.row_balls()[stationary]
    result["ball"].update(own_ball=float((picked == holder).mean()),
                          picked_radius=float(balls.radii[picked].mean()),
                          median_radius=float(np.median(balls.radii)))
    return result


def report(results, pair):
    rs = stored(results, pair)
    if not rs:
        return "no results"
    lines = [f"`{pair}`: D*'s own stationary transitions (s' = s, true reward "
             f"{rs[0]['stationary_reward']:.2f}) looked up again by the transition lookup, per "
             "scope of Eq. 15's neighbours. r_hat - sd: what reward_penalty=1 pays; own ball: "
             "the share that Eq. 16 sends to the ball holding the transition; radius: of the "
             "balls it picks, against the median ball's.", "",
             "| seed | stationary | " + " | ".join(f"{s}: r_hat, r_hat - sd, share > 0" for s in SCOPES)
             + " | ball: own ball | ball: radius picked / median |",
             "|---:|---:|" + "---|" * len(SCOPES) + "---:|---:|"]
    for r in rs:
        cells = [f"{r[s]['r_hat']:+.3f}, {r[s]['penalised']:+.3f}, {r[s]['paid_above_0']:.2f}" for s in SCOPES]
        lines.append(f"| {r['seed']} | {r['stationary']} | " + " | ".join(cells)
                     + f" | {r['ball']['own_ball']:.2f} | {r['ball']['picked_radius']:.2f} / "
                       f"{r['ball']['median_radius']:.2f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main(__doc__, "stationary_lookup", "What the transition lookup pays a move into a wall: "
         "`python benchmarks/stationary_lookup.py`", run_seed, report, "large-start-ppo", 20)
