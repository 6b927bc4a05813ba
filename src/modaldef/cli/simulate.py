"""`modaldef simulate SCENE -o OUT`: run a free-body scene file to an .npz of arrays, an .mp4 video
an animated glTF (.glb / .gltf), a USD point cache (.usd / .usda / .usdc) or the sound of its
modes (.wav, modaldef.sound)."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import OptionError


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("simulate", help="run a scene file (free bodies, ground, joints) to .npz or .mp4",
                       description="Run a scene (TOML; see docs/scenes.md) and write the result: .npz "
                                   "(arrays per frame), .mp4 (rendered offscreen) or .glb/.gltf (animated glTF: "
                                   "a node per body, its frame and modal coordinates as animation channels) or "
                                   ".usd/.usda/.usdc (each body's surface as a USD point cache; needs usd-core).")
    p.add_argument("scene", help="scene file (.toml)")
    p.add_argument("-o", "--output", required=True, help="output file: .npz, .mp4, .glb, .gltf, .usd, .usda, .usdc or .wav")
    p.add_argument("--duration", type=float, default=None, help="override the scene's duration [s]")
    p.add_argument("--fps", type=float, default=None, help="override the scene's output frame rate")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--warp", action="store_true", help="modal warping for every body (as `warp = true` on each [[body]])")
    return p


def run(args) -> int:
    from ..runtime.scene import Scene

    out = Path(args.output)
    if out.suffix.lower() not in (".npz", ".mp4", ".glb", ".gltf", ".usd", ".usda", ".usdc", ".wav"):
        raise OptionError(f"-o/--output must end in .npz, .mp4, .glb, .gltf, .usd, .usda, .usdc or .wav, got '{out}'")
    if out.suffix.lower() in (".usd", ".usda", ".usdc"):
        from ..export.usd import _pxr

        _pxr()   # usd-core missing: say so before simulating
    if args.duration is not None and not args.duration >= 0:
        raise OptionError(f"--duration must be >= 0, got {args.duration}")
    if args.fps is not None and not args.fps > 0:
        raise OptionError(f"--fps must be > 0, got {args.fps}")
    t0 = time.perf_counter()
    scene = Scene.from_toml(args.scene)
    if args.warp:
        scene.set_warp(None, True)
    if out.suffix.lower() in (".glb", ".gltf"):
        from ..export.gltf import check_scene_gltf

        check_scene_gltf(scene)                 # warped bodies: say so before simulating
    t1 = time.perf_counter()
    if out.suffix.lower() == ".wav" and scene.sound is None:
        scene.enable_sound()                    # (the file's [sound] table sets where and how)
    rec = scene.run(duration=args.duration, fps=args.fps, progress=not args.no_progress)
    t2 = time.perf_counter()
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".npz":
        from ..export.video import save_npz

        save_npz(out, rec)
    elif out.suffix.lower() in (".glb", ".gltf"):
        from ..export.gltf import write_scene_gltf

        write_scene_gltf(out, scene, rec)
    elif out.suffix.lower() in (".usd", ".usda", ".usdc"):
        from ..export.usd import write_scene_usd

        write_scene_usd(out, scene, rec)
    elif out.suffix.lower() == ".wav":
        scene.sound.write_wav(out)
    else:
        from ..export.video import write_video

        write_video(out, rec, scene.spec, progress=not args.no_progress,
                    audio=None if scene.sound is None else (scene.sound.audio(), scene.sound.rate))
    t3 = time.perf_counter()
    steps = scene.n_steps
    print(f"{args.scene}: {scene.n_bodies} bodies, {steps} steps in {t2 - t1:.2f} s "
          f"({steps / max(t2 - t1, 1e-9):.0f} steps/s; setup {t1 - t0:.2f} s); wrote {out} "
          f"({len(rec['time'])} frames, {t3 - t2:.2f} s)", file=sys.stderr)
    return 0
