"""Does a learned pick servo toward the part, or replay a demonstration? Two measurements.

1. **Probe** (``--data STORE``): how well each camera's frozen-trunk features of an episode's first
   frame predict the expert's total x/y correction in that episode (ridge regression, 5-fold
   cross-validated R^2). A camera near 1 carries where the part is relative to the gripper; near or
   below 0 it does not.
2. **Response** (``--ckpt DIR``): on held-out pick starts, the x/y distance the policy's first action
   chunk moves against the distance it needed to move (the part's axis minus the tool's): the
   slope and the correlation per axis. The expert's slope is about 1 (it corrects ~97 % within the
   first 8 steps); a policy that replays its nearest demonstration shows a slope near 0.

    python benchmarks/skill_servo.py --data data/pick.zarr
    python benchmarks/skill_servo.py --ckpt ckpt/pick --episodes 20

Measured numbers and what they changed are in docs/SKILLS.md ("What limits the learned pick").
"""

from __future__ import annotations

import argparse

import numpy as np


def probe(store_path: str, size: int, folds: int = 5, ridge: float = 10.0) -> dict[str, tuple[float, float]]:
    """Camera -> cross-validated R^2 (x, y) of the first frame's features for the episode's correction."""
    import torch

    from skillpoint.data.store import DemoStore
    from skillpoint.policy.features import compute_features
    from skillpoint.policy.pretrained import build_pretrained_trunk

    store = DemoStore.open(store_path)
    ends = np.asarray(store.episode_ends)
    starts = np.r_[0, ends[:-1]]
    actions = store.read("action")
    target = np.array([actions[a:b, :2].sum(axis=0) for a, b in zip(starts, ends, strict=True)])
    torch.set_num_threads(2)
    trunk = build_pretrained_trunk("efficientnet-lite0", size).eval()
    first = [store.episode(i) for i in range(len(ends))]  # each episode's frames
    out = {}
    for camera in ("wrist", "front", "side"):
        frames = np.stack([episode[camera][0] for episode in first])
        x = compute_features(trunk, frames).reshape(len(frames), -1).astype(np.float64)
        x = (x - x.mean(axis=0)) / (x.std(axis=0) + 1e-6)
        index, r2 = np.arange(len(x)), []
        for k in range(folds):
            test = index[k::folds]
            train = np.setdiff1d(index, test)
            mean = target[train].mean(axis=0)
            a = x[train]
            w = a.T @ np.linalg.solve(a @ a.T + ridge * np.eye(len(a)), target[train] - mean)
            pred = x[test] @ w + mean
            resid = ((pred - target[test]) ** 2).sum(axis=0)
            r2.append(1 - resid / ((target[test] - target[test].mean(axis=0)) ** 2).sum(axis=0))
        rx, ry = np.mean(r2, axis=0)
        out[camera] = (float(rx), float(ry))
    return out


def response(ckpt: str, episodes: int, first_seed: int) -> dict[str, tuple[float, float]]:
    """Axis -> (slope, correlation) of the first chunk's x/y motion against the needed one."""
    import torch

    from skillpoint.policy import load_policy
    from skillpoint.policy.view import policy_frame
    from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
    from skillpoint.skills.handover import HandoverNoise, start_skill

    policy = load_policy(ckpt)
    size = policy.config.image_shape[0]
    env = GearAssemblyEnv(EnvConfig(task="gear-3-shuffled", policy_size=(size, size), scene_size=(64, 64)))
    need, moved = [], []
    for seed in range(first_seed, first_seed + episodes):
        env.reset(seed=seed)
        start = start_skill(env, "pick", np.random.default_rng([7, seed]), HandoverNoise())
        obs = env.policy_observation()
        torch.manual_seed(seed)
        policy.reset()
        chunk = [policy.select_action(policy_frame(obs, obs["ee_pose"].astype(np.float64))) for _ in range(8)]
        moved.append(np.asarray(chunk)[:, :2].sum(axis=0) * env.config.max_delta_m)
        need.append(env.gear_states()[start.gear].pos[:2] - env.tcp_pose()[:2])
    env.close()
    n, m = np.asarray(need), np.asarray(moved)
    return {
        axis: (float(np.polyfit(n[:, i], m[:, i], 1)[0]), float(np.corrcoef(n[:, i], m[:, i])[0, 1]))
        for i, axis in enumerate("xy")
    }


def main() -> None:
    from rich.console import Console
    from rich.table import Table

    from skillpoint.seeds import DEV_SEED

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", help="a pick store: probe its cameras' features")
    parser.add_argument("--size", type=int, default=128, help="trunk input size for the probe, px")
    parser.add_argument("--ckpt", help="a pick checkpoint: measure its first chunk's response")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=DEV_SEED)
    args = parser.parse_args()
    console = Console()
    if args.data:
        table = Table(title=f"probe: first-frame features -> the expert's x/y correction ({args.data})")
        for col in ("camera", "R^2 x", "R^2 y"):
            table.add_column(col)
        for camera, (rx, ry) in probe(args.data, args.size).items():
            table.add_row(camera, f"{rx:.2f}", f"{ry:.2f}")
        console.print(table)
    if args.ckpt:
        table = Table(title=f"response of the first chunk, {args.episodes} dev starts from {args.first_seed}")
        for col in ("axis", "slope (expert ~1)", "correlation"):
            table.add_column(col)
        for axis, (slope, corr) in response(args.ckpt, args.episodes, args.first_seed).items():
            table.add_row(axis, f"{slope:.2f}", f"{corr:.2f}")
        console.print(table)
    if not (args.data or args.ckpt):
        parser.error("give --data, --ckpt or both")


if __name__ == "__main__":
    main()
