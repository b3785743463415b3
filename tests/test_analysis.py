import json
import warnings

import numpy as np
import pytest

from mjx_quad import analysis, body, cli, gait, render
from mjx_quad.replay import replay

from conftest import TINY, run_notebook

PICTURES = ("footfall.png", "neural_traces.png", "fragility.png", "period_experiment.png",
            "carpet_experiment.png", "gene_drift.png", "fitness.png", "engines.png")


@pytest.fixture(scope="module")
def saved(tiny_result, tmp_path_factory):
    return tiny_result.save(tmp_path_factory.mktemp("r") / "tiny")


def test_frames_are_not_blank_and_follow_the_robot():
    q, _ = body.start_pose("walk")
    poses = np.stack([q, q, q])
    poses[1, 0] += 0.5          # the robot moved forward; the tracking camera moves with it
    poses[2, 7:15] = [1.2, -2.0, 1.2, -2.0, -1.2, 2.0, -1.2, 2.0]   # legs bent
    f = render.frames(poses, every=1, width=160, height=120)
    assert f.shape == (3, 120, 160, 3) and f.dtype == np.uint8
    assert all(x.std() > 10 for x in f)                      # not a blank image
    assert np.abs(f[0].astype(int) - f[2]).mean() > 1.0     # the pose shows
    with pytest.raises(render.RenderError, match="at most"):
        render.frames(poses, width=4000, height=100)
    # longer legs (Config.leg_scale) are drawn as the physics has them: the same pose differs
    pose = body.start_pose("walk", 1.5)[0][None]
    long, short, again = (render.frames(pose, every=1, width=160, height=120, leg_scale=k)
                          for k in (1.5, None, 1.5))
    changed = lambda a, b: (np.abs(a[0].astype(int) - b[0]).max(-1) > 40).mean()
    assert changed(long, again) == 0 and changed(long, short) > 0.002   # the legs' pixels


def test_video_files(tmp_path):
    import imageio.v3 as iio
    traj = replay(TINY, np.zeros(TINY.genome_size))
    f = render.frames(traj.qpos, every=20, width=160, height=120)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mp4 = render.write(f, tmp_path / "w.mp4", fps=10)
    assert not [w for w in caught if "fork" in str(w.message)]   # ffmpeg spawned, not forked
    gif = render.write(f, tmp_path / "w.gif", fps=10)
    assert iio.imread(gif, index=None).shape[0] == len(f) == 5
    assert iio.imread(mp4, index=None).shape[0] == len(f)
    with pytest.raises(render.RenderError, match="mp4 or .gif"):
        render.write(f, tmp_path / "w.avi", fps=10)


def test_cli_analyze_and_render(saved, capsys):
    assert cli.main(["analyze", str(saved), "--retrials", "4"]) == 0
    out = capsys.readouterr().out
    assert "distance" in out and "gait" in out and "fitness" in out
    for name in PICTURES:
        assert (saved / "analysis" / name).stat().st_size > 5000, name
    s = json.loads((saved / "analysis" / "summary.json").read_text())
    assert set(s["engines"]) == {"native", "mjx"} and set(s["agree_with_mjx"]) == {"native"}
    assert s["gait"]["feet"] in gait.GAITS
    assert len(s["period_experiment"]["mean"]) == 9 and s["distance"] == pytest.approx(
        s["speed"] * TINY.trial_seconds)
    carpet = s["carpet_experiment"]
    assert np.shape(carpet["distances"]) == (len(analysis.CARPET_FRICTIONS),
                                             len(s["period_experiment"]["distances"][0]))
    assert carpet["at"] == pytest.approx(max(analysis.CARPET_MIN_AT,
                                             0.5 * carpet["own_floor_mean"]))
    video = saved / "w.gif"
    assert cli.main(["render", str(saved), "-o", str(video), "--seconds", "0.2",
                     "--size", "160x120"]) == 0
    assert video.stat().st_size > 1000


def test_cli_errors(saved, tmp_path, capsys):
    assert cli.main(["analyze", str(tmp_path)]) == 2
    assert cli.main(["analyze", str(saved), "--engine", "ode", "--compare", ""]) == 2
    assert cli.main(["render", str(saved), "--size", "big"]) == 2
    assert cli.main(["render", str(saved), "--steer", "-1"]) == 2   # a walk result
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and "engine" in err[1] and "--size" in err[2] and "turn" in err[3]


def test_notebook_runs_on_a_tiny_result(saved):
    env = {"MJX_QUAD_RESULT": str(saved), "MJX_QUAD_RETRIALS": "4",
           "MJX_QUAD_COMPARE": "native"}      # the kernel would compile MJX anew
    text, images = run_notebook("analysis.ipynb", env, saved)
    assert "gait" in text and "period x 2.000" in text
    assert images == 9      # eight pictures and the engine comparison


@pytest.mark.parametrize("symmetry,rear_hip", [("shared_outputs", 2), ("single", 4)])
def test_lags_read_the_rear_legs_own_output_column(symmetry, rear_hip):
    from mjx_quad import Config, plots
    cfg = Config(symmetry=symmetry, trial_seconds=0.5)
    g = np.random.default_rng(0).normal(size=cfg.genome_size).astype(np.float32)
    traj = replay(cfg, g, engine="native")
    hip, knee = plots.leg_outputs(traj.outputs, symmetry, 2)
    np.testing.assert_array_equal(hip, traj.outputs[:, rear_hip])
    np.testing.assert_array_equal(knee, traj.outputs[:, rear_hip + 1])
    lags = plots.lag_stats(traj, symmetry, 2)   # was an IndexError for shared outputs
    assert set(lags) == {"output_lag_s", "hip_reversal_lag_s"}


def test_founder_stats_measures_offsets_around_the_wrap():
    """Phase offsets wrap at 1: a best genome whose offset wanders by 0.01 around 0 has a
    spread of about 0.01, not the 0.5 an ordinary std of 0.99s and 0.01s gives."""
    from mjx_quad.analysis import circular_std, founder_stats
    rng = np.random.default_rng(0)
    n = 50
    h = np.zeros((n, 10))
    h[:, -3] = 0.5 + rng.normal(0, 0.02, n)                 # period (s)
    h[:, -2] = np.mod(rng.normal(0, 0.01, n), 1.0)           # lr offset, around 0
    h[:, -1] = 0.3 + rng.normal(0, 0.01, n)                  # fr offset, away from the wrap
    s = founder_stats(h)["oscillator_std_after"]
    assert 0.005 < s[1] < 0.02 and s[2] == pytest.approx(h[10:, -1].std(), rel=0.01)
    assert s[0] == pytest.approx(h[10:, -3].std())
    assert circular_std([0.2, 1.2, -0.8]) == pytest.approx(0.0, abs=1e-6)
