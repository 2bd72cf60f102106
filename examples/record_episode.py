"""Record an episode of PID on the paper's sine task with Gymnasium's RecordVideo.

    python examples/record_episode.py                          # out/video/*.mp4, 5 s
    python examples/record_episode.py --scenario paper-sine-dr --gif docs/img/episode.gif

The environment draws its scope picture (rate error against the envelope, voltage,
carrier rate; see gimbal_gym.scope) at render_mode="rgb_array". Its render_fps is one
frame per control period (1000), so the video runs in real time; the picture changes 50
times per episode second. --gif also writes those pictures of the first --gif-seconds as
an animated GIF.
"""

import argparse
import time
from pathlib import Path

import gymnasium as gym
from gymnasium.wrappers import RecordVideo

import gimbal_gym
from gimbal_gym.policies import PID


def record(out: Path, scenario: str, seed: int, **overrides) -> tuple[Path, list, float]:
    """One episode under RecordVideo; returns the video, the distinct pictures in order
    and the seconds it took."""
    env = gym.make(gimbal_gym.ENV_ID, scenario=scenario, render_mode="rgb_array", **overrides)
    env = RecordVideo(env, str(out), episode_trigger=lambda episode: True, disable_logger=True)
    started = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    pid, pictures, done = PID(), [], False
    while not done:
        obs, _, terminated, truncated, _ = env.step(pid(obs))
        done = terminated or truncated
        picture = env.render()
        if not pictures or picture is not pictures[-1]:
            pictures.append(picture)
    env.close()  # writes the video
    (video,) = sorted(out.glob("*.mp4"), key=lambda p: p.stat().st_mtime)[-1:]
    return video, pictures, time.perf_counter() - started


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-sine")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episode-seconds", type=float, default=5.0)
    parser.add_argument("--out", type=Path, default=Path("out/video"))
    parser.add_argument("--gif", type=Path, default=None, help="also write an animated GIF")
    parser.add_argument("--gif-seconds", type=float, default=1.6)
    args = parser.parse_args(argv)
    video, pictures, seconds = record(
        args.out, args.scenario, args.seed, episode_seconds=args.episode_seconds
    )
    print(f"{video} ({args.episode_seconds:g} s episode recorded in {seconds:.1f} s)")
    if args.gif is not None:
        import imageio.v3 as iio

        frames = pictures[: round(args.gif_seconds * 50)]
        args.gif.parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(args.gif, frames, duration=20, loop=0)  # 20 ms: real time
        print(f"{args.gif} ({len(frames)} pictures, {args.gif.stat().st_size // 1024} KiB)")


if __name__ == "__main__":
    main()
