"""The solution notebook runs headlessly in both modes, and in full mode its videos show the model."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import nbformat
import numpy as np
import pytest
from corpus import solution_function
from lab3 import DEFAULT_SOLUTION, LAB
from notebook_runner import errors_of, execute
from test_prediction_frames import cart_columns, whole_cart_in

pytestmark = pytest.mark.kernel  # every test here starts kernels or grader processes

VIDEOS = ("random_episode", "true_dynamics", "predictions", "untrained", "past_termination")
FRAME_SHAPE = (400, 600, 3)  # CartPole renders 600x400 RGB frames
PREDICTION_VIDEOS = ("true_dynamics", "predictions", "untrained")
MIN_SECONDS = 3.0  # a video shorter than this is over before a student can follow it
DATA_CELL = "7902cec2"  # collects the training and held-out sets
# Cells before DATA_CELL that only show things: the Q1 episode, the self-checks, the Q2 demo.
SHOWING_CELLS = ("327437bd", "7371ce77", "8fb60d4c", "2e8b41af")


def video_of(folder: Path) -> tuple[np.ndarray, float]:
    """The frames of the folder's video and its frames per second."""
    (video,) = folder.glob("*.mp4")  # exactly one video per folder: the notebook clears old ones
    assert video.stat().st_size > 0
    return iio.imread(video), iio.immeta(video)["fps"]


def test_grading_mode_runs_and_writes_no_video(tmp_path):
    nb, quality = execute(DEFAULT_SOLUTION, tmp_path, grading=True, expression="MODEL_QUALITY")
    assert errors_of(nb) == []
    assert not (tmp_path / "videos").exists() or not list((tmp_path / "videos").rglob("*.mp4"))
    # even the short training beats "predict no change"
    assert quality["held_out_mse"] < quality["baseline_mse"]


@pytest.mark.slow
def test_full_mode_writes_videos_that_show_the_model(tmp_path):
    nb, quality = execute(DEFAULT_SOLUTION, tmp_path, grading=False, expression="MODEL_QUALITY")
    assert errors_of(nb) == []
    videos = {name: video_of(tmp_path / "videos" / name) for name in VIDEOS}
    frames = {name: video for name, (video, _) in videos.items()}
    for name, video in frames.items():
        assert video.ndim == 4 and video.shape[1:] == FRAME_SHAPE, name
        assert len(video) > 5, name
    for name in VIDEOS:  # the random episode's (about 20 steps) too: a short one plays slower
        seconds = len(frames[name]) / videos[name][1]
        assert seconds >= MIN_SECONDS, f"{name} lasts {seconds:.1f} s"
    # The prediction video replays the true episode's actions through the model: the same start
    # (up to the lossy encoder's noise, which depends on the whole video), but its frames are
    # rendered from the predicted states, not the true ones.
    true, predicted = frames["true_dynamics"], frames["predictions"]
    assert np.abs(true[0].astype(int) - predicted[0].astype(int)).mean() < 0.1
    n = min(len(true), len(predicted))
    assert any(not np.array_equal(true[i], predicted[i]) for i in range(1, n))
    # An untrained model's prediction is visibly different from the truth.
    untrained = frames["untrained"]
    m = min(len(true), len(untrained))
    assert np.abs(true[m - 1].astype(int) - untrained[m - 1].astype(int)).mean() > 1.0
    # Past the end of the episode the predicted cart leaves the screen (around step 70): every
    # frame still shows the whole cart, held at the edge, and the line under the video says so.
    for k, frame in enumerate(frames["past_termination"]):
        assert whole_cart_in(cart_columns(frame)), f"past_termination frame {k}: cart not whole"
    said = "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", []))
    assert "the predicted cart left the screen on the" in said
    # The trained model is far better than "predict no change" (figures: benchmarks/).
    assert quality["held_out_mse"] < quality["baseline_mse"] / 1000
    assert quality["tracked"] >= 0.8
    # The self-check cells ran the grader's public checks in the notebook's own kernel.
    text = "".join(
        o.get("text", "") for cell in nb.cells for o in cell.get("outputs", []) if "text" in o
    )
    for question in LAB.question_ids:
        assert f"{question} self-check: " in text
    assert "FAIL" not in text
    # Each video is embedded inline, so it plays in Colab too.
    html = "".join(
        o.get("data", {}).get("text/html", "")
        for cell in nb.cells
        for o in cell.get("outputs", [])
        if o.get("output_type") == "display_data"
    )
    assert html.count("data:video/mp4;base64,") == len(VIDEOS)


def test_the_data_do_not_depend_on_which_cells_ran(tmp_path):
    # A student who skips the demo and the self-check cells (which draw from the same global random
    # generators as simple_policy) collects exactly the same data as one who runs them all.
    nb = nbformat.read(DEFAULT_SOLUTION, as_version=4)
    ids = [cell.get("id") for cell in nb.cells]
    upto = ids[: ids.index(DATA_CELL) + 1]
    assert set(SHOWING_CELLS) <= set(upto)
    data = "[len(train_states), float(np.sum(train_states)), float(np.sum(test_actions))]"
    (tmp_path / "all").mkdir()
    (tmp_path / "skipped").mkdir()
    _, everything = execute(DEFAULT_SOLUTION, tmp_path / "all", False, data, cell_ids=upto)
    needed = [i for i in upto if i not in SHOWING_CELLS]
    _, skipped = execute(DEFAULT_SOLUTION, tmp_path / "skipped", False, data, cell_ids=needed)
    assert everything == skipped


# --- the student's videos -----------------------------------------------------------------------

# Cells of the notebook a video of predictions needs (setup, the env, the recorder, the wrapper).
VIDEO_CELLS = ["5b769de0", "052a8aac", "bf820195", "82b99c6b", "8f0e7d65"]
DIVERGING = """
class Diverging(torch.nn.Module):
    # a model gone wrong: its predictions leave the screen at once, then stop being numbers
    def forward(self, x):
        far = torch.tensor([1e6, 0.0, 0.0, 0.0]) * (1 + x[:, 4:5])
        return torch.where(x[:, :1].abs() > 1e5, torch.full_like(far, float("nan")), far)


predicting = ShowCartPolePredictions(
    make_env(render_mode="rgb_array"), Diverging(), ignore_termination=True
)
recorder = record_episodes(predicting, "diverging")
replay(recorder, [1] * 30, seed=0)
recorder.close()
say_if_diverged(predicting)
"""


def test_a_diverging_prediction_is_drawn_at_the_screen_s_edge_and_said(tmp_path):
    # (pygame drew a cart a million metres off with an OverflowError before)
    nb = nbformat.read(DEFAULT_SOLUTION, as_version=4)
    cells = [c for c in nb.cells if c.get("id") in VIDEO_CELLS]
    cells.append(nbformat.v4.new_code_cell(solution_function("to_inputs")))
    cells.append(nbformat.v4.new_code_cell(DIVERGING))
    nb.cells = cells
    path = tmp_path / "diverging.ipynb"
    nbformat.write(nb, path)
    ran, diverged_at = execute(path, tmp_path, grading=False, expression="predicting.diverged_at")
    assert errors_of(ran) == []
    assert diverged_at == 1
    said = "".join(o.get("text", "") for cell in ran.cells for o in cell.get("outputs", []))
    assert "The model's prediction diverged at step 1" in said
    video, fps = video_of(tmp_path / "videos" / "diverging")
    assert len(video) / fps >= MIN_SECONDS  # 31 frames, played at 10 a second


def test_a_notebook_whose_only_errors_are_an_optional_stub_ran_without_errors(tmp_path):
    from corpus import grade, make_submission

    from grader.authoring.build import CODE_STUB

    stub = "def collect_long_data(env, num_episodes, p_random, num_steps):\n"
    stub += CODE_STUB.format(indent="    ", name="collect_long_data")
    path = make_submission(tmp_path, "no-extension.ipynb", {"collect_long_data": stub})
    results = grade(path)
    execution = results.execution
    assert execution.status == "ok" and execution.errors == (), execution
    (cell,) = execution.optional_not_done
    assert "optional collect_long_data is not done yet" in execution.message
    assert f"cell {cell}" in execution.message
    assert results.score == results.max_score
