# %% [markdown]
# # quadhzd quick start: a Vision 60 trot from scratch
#
# Load the robot, optimize a trot (few collocation points, so this runs in about a minute),
# look at it, re-simulate it in our hybrid simulator, and play it back in MuJoCo.
# Runs headless (MPLBACKEND=Agg); set QUADHZD_EXAMPLE_OUT to choose the output folder.

# %%
import os
from pathlib import Path

import numpy as np

from quadhzd.model.robot import load_robot
from quadhzd.opt import ProblemOptions, optimize, summary_lines
from quadhzd.opt.verify import check_gait
from quadhzd.sim.runs import simulate_gait
from quadhzd.viz.plots import save_all

out = Path(os.environ.get("QUADHZD_EXAMPLE_OUT", "quickstart_out"))
out.mkdir(parents=True, exist_ok=True)
robot = load_robot("vision60")
print(robot.info())

# %% [markdown]
# ## Optimize: the HZD NLP of the paper (closed loop, Hermite-Simpson)

# %%
result = optimize(robot, "trot", ProblemOptions(nodes=4))
print("\n".join(summary_lines(result)))
gait = result.gait
gait.save(out / "trot.npz")

# %% [markdown]
# ## Check it with Pinocchio's numerics (not the CasADi code the NLP used)

# %%
for name, value in check_gait(robot, gait).items():
    print(f"{name:<16} {value:.2e}")

# %% [markdown]
# ## Pictures: phase portraits, torques, contact forces, footfalls

# %%
paths = save_all(gait, out / "plots")
print(len(paths), "figures in", out / "plots")

# %% [markdown]
# ## Re-simulate one step in closed loop (IO controller, state-triggered impacts)

# %%
run = simulate_gait(robot, gait, steps=1)
print(run.status, f"{run.t[-1]:.3f} s")
err = np.abs(np.interp(gait.t, run.t, run.x[:, 2]) - gait.q[:, 2]).max()
print(f"max body-height difference to the design: {err * 1000:.2f} mm")

# %% [markdown]
# ## Play it back in MuJoCo (an engine we did not write) with the paper's PD law

# %%
try:
    from quadhzd.playback import playback

    res = playback(gait, robot, seconds=float(os.environ.get("QUADHZD_EXAMPLE_SECONDS", 2.0)))
    print(res.summary())
except ImportError as exc:  # mujoco is optional: pip install quadhzd[mujoco]
    print(exc)
