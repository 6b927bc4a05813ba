"""Run a numbered example scene: `python examples/run_example.py 01_drop [--headless] [-o out.mp4]`.

Each example folder holds a scene.toml whose first comment says what it shows.  --headless runs
the scene and prints a summary (what tests/test_examples.py does); -o writes .npz or .mp4.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("name", help="example folder, e.g. 01_drop")
    p.add_argument("--headless", action="store_true", help="no output file, print a summary")
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("-o", "--output", default=None, help=".npz or .mp4")
    a = p.parse_args(argv)
    from modaldef.runtime import Scene

    scene = Scene.from_toml(HERE / a.name / "scene.toml")
    rec = scene.run(duration=a.duration)
    if a.output and not a.headless:
        from modaldef.export.video import save_npz, write_video

        (save_npz if a.output.endswith(".npz") else lambda o, r: write_video(o, r, scene.spec))(a.output, rec)
    print(f"{a.name}: t = {scene.time:.3f} s, positions {scene.body_positions.round(4).tolist()}", file=sys.stderr)
    return rec


if __name__ == "__main__":
    main()
