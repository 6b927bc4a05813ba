"""Sound from the modes: the step's drive recovered exactly, a struck ball ringing at its modal
frequencies and decaying at its Rayleigh rate, silence outside the audible band, a .wav file."""
from __future__ import annotations

import wave

import numpy as np
import pytest

import modaldef
from modaldef.cli.main import main
from modaldef.runtime import Scene
from modaldef.runtime.oscillators import transition
from modaldef.sound import step_drive


def test_the_step_drive_is_recovered_exactly():
    rng = np.random.default_rng(1)
    lam = rng.uniform(1e2, 1e7, 30)
    tr = transition(lam, 1e-5 * lam + rng.uniform(0, 5, 30), 1e-3)
    x0, j, g = rng.normal(size=(2, 30)), rng.normal(size=30), rng.normal(size=30) * lam
    x1 = tr.col_z * x0[0] + tr.col_v * (x0[1] + j) + tr.hold * g
    jj, gg = step_drive(tr, x0, x1)
    np.testing.assert_allclose(jj, j, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(gg, g, rtol=1e-7, atol=1e-9 * np.abs(g).max())


@pytest.fixture(scope="module")
def ball():
    return modaldef.precompute("sphere:0.1:6", modes=12, young=5e7, density=1000, damping=(0.0, 6.0))


def test_a_struck_ball_rings_at_its_modes_and_decays_at_its_rate(ball):
    sc = Scene.from_models([ball], dt=1e-3, gravity=[0, 0, 0])
    sc.enable_sound(listener=[0, 0, 1.0])
    sc.apply_impulse(0, sc.surface_point(0, [0.1, 0.0, 0.0]), [[-0.5, 0.0, 0.0]])
    sc.step(1000)                                              # 1 s
    a = sc.audio()
    assert len(a) == 44100 and np.all(np.isfinite(a)) and a.std() > 0
    # the spectrum's peak is at an audible mode's damped frequency
    n = 22050
    sp = np.abs(np.fft.rfft(a[:n] * np.hanning(n)))
    f = np.fft.rfftfreq(n, 1 / 44100)
    peak = f[np.argmax(sp)]
    lam, gam = sc.bodies.eigenvalues, sc.bodies.gamma
    fd = np.sqrt(lam - 0.25 * gam ** 2) / (2 * np.pi)
    assert np.min(np.abs(fd - peak)) < 2 * (f[1] - f[0]), (peak, fd)
    # it decays at the Rayleigh rate: gamma = 6 /s for every mode here, amplitude exp(-3 t)
    rms = [np.sqrt(np.mean(a[int(t * 44100):int(t * 44100) + 4410] ** 2)) for t in (0.2, 0.7)]
    assert rms[1] / rms[0] == pytest.approx(np.exp(-3.0 * 0.5), rel=0.1)


def test_the_compiled_sample_loop_is_the_numpy_loop(ball, monkeypatch):
    # modaldef/_sound_kernels.py against the numpy reference loop: the same samples to round-off;
    # drain() hands the samples over in pieces that add up to the whole
    import modaldef.sound as S

    if S._resonate() is None:
        pytest.skip("numba is not installed: only the numpy loop runs")
    runs = []
    for kind in ("numba", "numpy"):
        monkeypatch.setattr(modaldef._compiled, "KERNELS", kind)
        sc = Scene.from_models([ball], dt=1e-3, gravity=[0, 0, 0])
        sc.enable_sound(listener=[0, 0, 1.0])
        sc.apply_impulse(0, sc.surface_point(0, [0.1, 0.0, 0.0]), [[-0.5, 0.0, 0.0]])
        sc.step(150)
        first = sc.sound.drain()
        sc.step(150)
        runs.append(np.concatenate([first, sc.sound.drain()]))
        assert len(sc.audio()) == 0                            # drained: nothing kept
    assert len(runs[0]) == 13230 and np.abs(runs[1]).max() > 0
    np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-12 * np.abs(runs[1]).max())


def test_inaudible_modes_are_silent(tmp_path):
    soft = modaldef.precompute("sphere:0.1:4", modes=6, young=1e3, density=1000)    # a few Hz
    sc = Scene.from_models([soft], dt=1e-3, gravity=[0, 0, 0])
    sc.enable_sound()
    sc.apply_impulse(0, sc.surface_point(0, [0.1, 0.0, 0.0]), [[-0.5, 0.0, 0.0]])
    sc.step(100)
    assert len(sc.audio()) == 4410 and not np.any(sc.audio())
    with pytest.raises(modaldef.OptionError, match="enable_sound"):
        Scene.from_models([soft], dt=1e-3).audio()


def test_an_anchored_simulation_sounds_like_the_same_scene(ball):
    """Simulation and a one-body Scene hear the same modes the same way (to round-off)."""
    beam = modaldef.precompute("beam:0.3,0.02,0.02:12", fix_box=[(-1, -1, -1, 1e-6, 1, 1)], modes=8,
                               young=2e11, density=7800, damping=(1e-7, 1.0))
    sim = modaldef.Simulation(beam, dt=1e-3)
    sc = Scene.from_models([beam], dt=1e-3, gravity=[0, 0, 0])
    tip = modaldef.Points.nodes([int(np.argmax(beam.rest_positions[:, 0]))])
    lst = np.asarray(beam.center_of_mass) + [0, 0, 1.0]
    sim.enable_sound(listener=lst)
    sc.enable_sound(listener=lst)
    sim.apply_impulse(tip, [[0, 0, 0.01]])
    sc.apply_impulse(0, tip, [[0, 0, 0.01]])
    sim.step(200)
    sc.step(200)
    a, b = sim.audio(), sc.audio()
    assert len(a) == len(b) == 8820 and np.abs(a).max() > 0
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-6 * np.abs(a).max())
    sim.n_active_modes = 2                                     # retuned: only two modes ring on
    sim.step(100)
    assert len(sim.audio()) == 8820 + 4410


def test_simulate_writes_a_wav_and_an_mp4_with_sound(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text('dt = 0.001\nduration = 0.3\n[[ground]]\n[[body]]\nshape = "sphere:0.1:6"\n'
                     'young = 5e7\nmodes = 12\nposition = [0, 0, 0.2]\n')
    out = tmp_path / "s.wav"
    assert main(["simulate", str(scene), "-o", str(out), "--no-progress"]) == 0
    with wave.open(str(out)) as w:
        assert (w.getframerate(), w.getnchannels(), w.getsampwidth()) == (44100, 1, 2)
        x = np.frombuffer(w.readframes(w.getnframes()), "<i2")
    assert len(x) == pytest.approx(0.3 * 44100, abs=2)
    first_contact = np.flatnonzero(np.abs(x) > 0)
    assert len(first_contact) and first_contact[0] > 0.1 * 44100       # silent in the air, rings on impact
    assert np.abs(x).max() == pytest.approx(0.9 * 32767, abs=2)
    scene.write_text(scene.read_text().replace("duration = 0.3\n", "duration = 0.3\n[sound]\nenable = true\n"
                                                                     "listener = [0, 1, 0.5]\n"))
    mp4 = tmp_path / "s.mp4"
    assert main(["simulate", str(scene), "-o", str(mp4), "--no-progress"]) == 0
    import imageio_ffmpeg
    import subprocess

    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-i", str(mp4)], capture_output=True, text=True)
    assert "Audio: aac" in probe.stderr and "Video: h264" in probe.stderr


def test_material_presets_ring_as_their_loss_factor_says(tmp_path):
    from modaldef.sound import MATERIALS, PRESET_BAND_HZ, material_preset, rayleigh_for_loss_factor

    for name, (E, nu, rho, eta) in MATERIALS.items():
        ak, am = rayleigh_for_loss_factor(eta)
        for f in PRESET_BAND_HZ:                              # exactly eta at both ends of the band
            w = 2 * np.pi * f
            assert (ak * w * w + am) / w == pytest.approx(eta, rel=1e-12)
        assert material_preset(name)["young"] == E
    with pytest.raises(modaldef.OptionError, match="presets are"):
        material_preset("cheese")
    # glass chimes in a scene file (a compact glass ball's modes are too small to see: the visual
    # cull drops them): the preset's damping, and a body's own young wins over the preset's
    scene = tmp_path / "g.toml"
    scene.write_text('gravity = [0, 0, 0]\n[[body]]\nshape = "beam:1,0.02,0.02:20"\nmaterial = "glass"\nmodes = 6\n'
                     '[[body]]\nshape = "beam:1,0.02,0.02:20"\nmaterial = "glass"\nyoung = 1e10\nmodes = 6\n'
                     'position = [0, 1, 0]\n')
    sc = Scene.from_toml(scene)
    p = sc.modal_parameters(0)
    np.testing.assert_allclose(p["damping"], rayleigh_for_loss_factor(1e-3))
    f0 = np.sqrt(sc.bodies.bodies[0].eigenvalues) / (2 * np.pi)
    f1 = np.sqrt(sc.bodies.bodies[1].eigenvalues) / (2 * np.pi)
    np.testing.assert_allclose(f0 / f1, np.sqrt(6.5e10 / 1e10), rtol=1e-9)   # its own young wins
    bad = tmp_path / "b.toml"
    bad.write_text('[[body]]\nshape = "beam:1,0.02,0.02:20"\nmaterial = "cheese"\n')
    with pytest.raises(modaldef.OptionError, match="body\\[0\\].material.*presets are"):
        Scene.from_toml(bad)
