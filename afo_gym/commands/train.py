"""Train a Stable-Baselines3 policy on an afo_gym env (native vector env, SB3 adapter).

Example (the documented run, see BENCHMARKS.md):

    afo-gym train --env AFO-HalfCar-v0 --algo PPO --total-timesteps 1500000 \
        --n-envs 16 --seed 0 --out runs/ppo_estimate \
        --env-kwargs '{"road": "iso8608", "road_class": "C", "speed": 20.0}'
    afo-gym train --seeds 0,1,2 --backend ray --workers 2 ...   # three seeds on Ray

Writes into ``--out``: ``model.zip`` (loadable with ``PPO.load`` etc.), ``vecnormalize.pkl``,
``settings.json`` (every setting), ``checkpoints/``, ``best/`` (EvalCallback),
``evaluations.npz``, ``progress.csv`` and TensorBoard event files (``tensorboard
--logdir DIR``), and ``learning_curve.png``.  Needs the ``sb3`` extra
(``pip install "afo-gym[sb3]"``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from afo_gym.commands import command_parser, load_sb3, positive_int, seed, seed_list
from afo_gym.commands.tune import BACKENDS, ray_session

#: The algorithms of :data:`agents.sb3.ALGOS` (named here so that ``--help`` needs no SB3).
ALGO_NAMES = ("PPO", "SAC", "TD3")


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__)
    p.add_argument("--env", default="AFO-HalfCar-v0", help="registered env id")
    p.add_argument("--algo", choices=ALGO_NAMES, default="PPO", help="SB3 algorithm")
    p.add_argument("--total-timesteps", type=int, default=200_000,
                   help="environment steps to train for (all envs together)")
    p.add_argument("--n-envs", type=int, default=16,
                   help="elements of the native vector env stepped together")
    p.add_argument("--seed", type=seed, default=0,
                   help="seed of the policy and the training envs (evaluation: seed + 10000)")
    p.add_argument("--seeds", type=seed_list, default=None,
                   help="comma-separated seeds (e.g. 0,1,2), one run each, into OUT/seed_<s> "
                        "(overrides --seed)")
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="what runs the --seeds runs: this process one after another, or a "
                        "process pool of --workers; or Ray tasks of one CPU each (needs the "
                        "tune extra, pip install \"afo-gym[tune]\")")
    p.add_argument("--workers", type=int, default=1,
                   help="runs of --seeds at the same time (processes, or the CPUs of the local "
                        "Ray)")
    p.add_argument("--address", default=None,
                   help="with --backend ray: join the Ray cluster at this address instead of "
                        "starting one on this machine")
    p.add_argument("--observe", choices=("estimate", "true", "measurement"), default=None,
                   help="what the policy sees (overrides env_kwargs['observe']; the env's "
                        "default is the estimate)")
    p.add_argument("--env-kwargs", type=json.loads, default={},
                   help="JSON dict of env keyword arguments")
    p.add_argument("--algo-kwargs", type=json.loads, default={},
                   help="JSON dict of algorithm keyword arguments, over the defaults of "
                        "default_algo_kwargs() (in this module)")
    p.add_argument("--eval-freq", type=positive_int, default=20_000,
                   help="evaluate every this many total env steps")
    p.add_argument("--eval-episodes", type=positive_int, default=8,
                   help="episodes per evaluation")
    p.add_argument("--checkpoint-freq", type=positive_int, default=100_000,
                   help="save a checkpoint every this many total env steps")
    p.add_argument("--resume", type=Path, default=None, metavar="DIR",
                   help="continue the run saved in this folder (model + normalisation)")
    return p


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = parser()
    args = p.parse_args(argv)
    if args.total_timesteps < 1 or args.n_envs < 1:
        p.error("--total-timesteps and --n-envs must be >= 1")
    if not isinstance(args.env_kwargs, dict) or not isinstance(args.algo_kwargs, dict):
        p.error("--env-kwargs and --algo-kwargs must be JSON objects")
    if args.workers < 1:
        p.error("--workers must be >= 1")
    if args.address and args.backend != "ray":
        p.error("--address needs --backend ray")
    if args.seeds and args.resume:
        p.error("--resume continues one run: give --seed, not --seeds")
    if args.observe:
        args.env_kwargs["observe"] = args.observe
    try:  # the env's own checks of its settings, before anything is written
        gym.make(args.env, **args.env_kwargs).close()
    except (gym.error.Error, TypeError, ValueError) as e:
        p.error(f"--env {args.env} --env-kwargs {json.dumps(args.env_kwargs)}: {e}")
    return args


def default_algo_kwargs(algo: str, n_envs: int) -> dict:
    """Hyper-parameters that work on AFO-HalfCar-v0 (overridable with --algo-kwargs)."""
    if algo == "PPO":
        # log_std_init -3: exploration noise of ~0.05 max_force (200 N on the half-car); SB3's
        # std 1 (random full-scale forces) buries the comfort signal and PPO plateaus at the
        # passive return. lr 1e-4 on 4096-step rollouts: steadier than 3e-4 on 2048, which
        # drifted between -1200 and -2800 when fed x̂ (BENCHMARKS.md).
        return dict(n_steps=max(64, 4096 // n_envs), batch_size=512, gamma=0.99,
                    gae_lambda=0.95, learning_rate=1e-4, ent_coef=0.0, n_epochs=10,
                    policy_kwargs=dict(log_std_init=-3.0))
    return dict(buffer_size=300_000, learning_starts=5_000, batch_size=256, gamma=0.99,
                train_freq=1, gradient_steps=max(1, n_envs // 4))


def plot_learning_curve(out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = np.load(out / "evaluations.npz")
    mean, std = data["results"].mean(axis=1), data["results"].std(axis=1)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(data["timesteps"], mean, label="evaluation return")
    ax.fill_between(data["timesteps"], mean - std, mean + std, alpha=0.3)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return")
    ax.set_title(out.name)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "learning_curve.png", dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> Path:
    args = parse_args(argv)
    if args.seeds is None:
        return train(args)
    runs = [argparse.Namespace(**{**vars(args), "seed": s, "seeds": None,
                                  "out": args.out / f"seed_{s}",
                                  "no_progress": args.no_progress or args.workers > 1
                                  or args.backend == "ray"})
            for s in args.seeds]
    bar = tqdm(total=len(runs), desc="train seeds", unit="run", disable=args.no_progress)
    if args.backend == "ray":
        with ray_session("train", args.address, args.workers) as ray:
            task = ray.remote(num_cpus=1)(train)
            pending = [task.remote(run) for run in runs]
            while pending:
                done, pending = ray.wait(pending)
                ray.get(done)
                bar.update(len(done))
    elif args.workers > 1:
        with mp.get_context("spawn").Pool(args.workers) as pool:
            for _ in pool.imap_unordered(train, runs):
                bar.update()
    else:
        for run in runs:
            train(run)
            bar.update()
    bar.close()
    print(f"trained seeds {list(args.seeds)} -> {args.out}/seed_<s>")
    return args.out


def train(args: argparse.Namespace) -> Path:
    """One training run of the parsed ``args`` (a single seed) into ``args.out``."""
    sb3 = load_sb3("train")
    import torch
    from stable_baselines3.common.callbacks import (
        BaseCallback,
        CheckpointCallback,
        EvalCallback,
    )
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)  # as fast as 2 threads here and far steadier
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    algo_kwargs = {**default_algo_kwargs(args.algo, args.n_envs), **args.algo_kwargs}
    settings = dict(env=args.env, algo=args.algo, total_timesteps=args.total_timesteps,
                    n_envs=args.n_envs, seed=args.seed, env_kwargs=args.env_kwargs,
                    algo_kwargs=algo_kwargs, eval_freq=args.eval_freq,
                    eval_episodes=args.eval_episodes, torch=torch.__version__)
    (out / sb3.SETTINGS_FILE).write_text(json.dumps(settings, indent=2))

    venv = sb3.make_vec_env(args.env, args.n_envs, args.seed, args.env_kwargs)
    eval_env = sb3.make_vec_env(args.env, 1, args.seed + 10_000, args.env_kwargs,
                                training=False)
    algo = sb3.ALGOS[args.algo]
    if args.resume:
        venv = VecNormalize.load(str(args.resume / sb3.NORMALIZE_FILE), venv.venv)
        model = algo.load(args.resume / sb3.MODEL_FILE, env=venv, device="cpu")
        settings["resumed_from"] = str(args.resume)
    else:
        model = algo("MlpPolicy", venv, seed=args.seed, verbose=0, **algo_kwargs)
    model.set_logger(configure(str(out), ["csv", "tensorboard"]))

    class SyncNormalization(EvalCallback):
        """EvalCallback that evaluates with the training run's observation statistics."""

        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                eval_env.obs_rms = venv.obs_rms
            return super()._on_step()

    class Progress(BaseCallback):
        """A plain tqdm bar of env steps (SB3's own bar needs ``rich``)."""

        def _on_training_start(self) -> None:
            self.bar = tqdm(total=args.total_timesteps, desc="train", unit="step",
                            disable=args.no_progress)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    per_env = max(1, args.eval_freq // args.n_envs)
    callbacks = [
        SyncNormalization(eval_env, n_eval_episodes=args.eval_episodes, eval_freq=per_env,
                          log_path=str(out), best_model_save_path=str(out / "best"),
                          deterministic=True, verbose=0),
        CheckpointCallback(max(1, args.checkpoint_freq // args.n_envs),
                           str(out / "checkpoints"), name_prefix="model",
                           save_vecnormalize=True),
        Progress(),
    ]
    start = time.perf_counter()
    model.learn(args.total_timesteps, callback=callbacks,
                reset_num_timesteps=args.resume is None)
    wall = time.perf_counter() - start
    model.save(out / sb3.MODEL_FILE)
    venv.save(str(out / sb3.NORMALIZE_FILE))
    settings["wall_time_s"] = round(wall, 1)
    (out / sb3.SETTINGS_FILE).write_text(json.dumps(settings, indent=2))
    if (out / "evaluations.npz").exists():
        plot_learning_curve(out)
    print(f"trained {args.algo} on {args.env} for {args.total_timesteps} steps in {wall:.0f} s"
          f" -> {out / sb3.MODEL_FILE}")
    return out
