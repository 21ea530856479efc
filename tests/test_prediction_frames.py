"""What a video of the model's predictions shows when the predicted cart leaves the screen (the
past-termination video drove it beyond the left edge around steps 70-90, with nothing said): the
cart stays in the frame, drawn at the edge with a red bar on that side, and a line under the
video says when it left. The notebook's own provided cells, run here without a kernel."""

from __future__ import annotations

import ast
import io
from contextlib import redirect_stdout

import nbformat
import numpy as np
import pytest
import torch
from lab3 import DEFAULT_STUDENT

# The cells a video of predictions needs: the setup, the imports, the env, the wrapper (and the
# definitions of the cell with to_inputs, whose other lines need the data).
CELLS = ("5b769de0", "052a8aac", "bf820195", "8f0e7d65")
DEFINITIONS_OF = ("3153ade7",)
RED = np.array([220, 30, 30])


@pytest.fixture(scope="module")
def notebook() -> dict:
    nb = nbformat.read(DEFAULT_STUDENT, as_version=4)
    cells = {c.get("id"): c.source for c in nb.cells}
    namespace: dict = {"__name__": "__main__"}
    exec(compile(cells[CELLS[0]], "setup", "exec"), namespace)
    exec(compile(cells[CELLS[1]], "imports", "exec"), namespace)
    for cell_id in DEFINITIONS_OF:
        tree = ast.parse(cells[cell_id])
        tree.body = [n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))]
        exec(compile(tree, cell_id, "exec"), namespace)
    for cell_id in CELLS[2:]:
        exec(compile(cells[cell_id], cell_id, "exec"), namespace)
    return namespace


class Constant(torch.nn.Module):
    """A model that predicts the same state whatever it is given."""

    def __init__(self, state: list[float]) -> None:
        super().__init__()
        self.state = torch.tensor([state], dtype=torch.float32)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.state.expand(len(x), 4)


def frame_after_one_step(notebook: dict, x: float) -> tuple[np.ndarray, object, str]:
    """The frame a video records after one predicted step to cart position `x` (pole upright),
    the wrapper, and what say_if_diverged prints under the video."""
    env = notebook["make_env"](render_mode="rgb_array")
    predicting = notebook["ShowCartPolePredictions"](
        env, Constant([x, 0.0, 0.0, 0.0]), ignore_termination=True
    )
    predicting.reset(seed=0)
    predicting.step(1)
    frame = predicting.render()
    said = io.StringIO()
    with redirect_stdout(said):
        notebook["say_if_diverged"](predicting)
    predicting.close()
    return frame, predicting, said.getvalue()


def cart_columns(frame: np.ndarray) -> np.ndarray:
    """The columns of the frame where the cart is: it is the only black block, 50 by 30 pixels
    (the track is a one-pixel black line; the pole, brown, hides the middle of the cart)."""
    black = (frame < 30).all(axis=2)
    return np.flatnonzero(black.sum(axis=0) >= 10)


def whole_cart_in(columns: np.ndarray) -> bool:
    return len(columns) >= 30 and columns.max() - columns.min() + 1 >= 48


@pytest.mark.parametrize("x", [-3.0, -2.3, 2.35, 4.0, 40.0])
def test_a_cart_beyond_the_screen_is_drawn_whole_at_its_edge_and_marked(notebook, x):
    frame, predicting, said = frame_after_one_step(notebook, x)
    assert frame.shape == (400, 600, 3)
    columns = cart_columns(frame)
    assert whole_cart_in(columns), f"x = {x}: the cart is not whole in the frame: {columns}"
    side = slice(0, 8) if x < 0 else slice(-8, None)
    other = slice(-8, None) if x < 0 else slice(0, 8)
    assert (frame[:, side] == RED).all(), "no red bar on the side where the cart went out"
    assert not (frame[:, other] == RED).all(axis=2).any()
    if x < 0:
        assert columns.min() >= 8  # beside the bar, not under it
    else:
        assert columns.max() < 600 - 8
    where = "left" if x < 0 else "right"
    assert f"At step 1 the predicted cart left the screen on the {where} (x = {x:.2f} m" in said
    assert "drawn at the edge, marked by a red bar" in said
    assert predicting.predicted_state[0] == pytest.approx(x)  # only the drawing is held back


def test_a_cart_in_view_is_drawn_where_it_is_and_nothing_is_said(notebook):
    frame, predicting, said = frame_after_one_step(notebook, -1.0)
    columns = cart_columns(frame)
    assert whole_cart_in(columns)
    centre = (columns.min() + columns.max()) / 2
    assert centre == pytest.approx(300 - 1.0 * 600 / 4.8, abs=2)  # 125 pixels a metre
    assert not (frame == RED).all(axis=2).any()
    assert said == "" and predicting.off_screen_at is None


def test_the_cart_that_comes_back_is_no_longer_marked(notebook):
    env = notebook["make_env"](render_mode="rgb_array")
    model = Constant([-3.0, 0.0, 0.0, 0.0])
    predicting = notebook["ShowCartPolePredictions"](env, model, ignore_termination=True)
    predicting.reset(seed=0)
    predicting.step(0)
    assert (predicting.render()[:, :8] == RED).all()
    model.state = torch.tensor([[0.5, 0.0, 0.0, 0.0]])
    predicting.step(0)
    assert not (predicting.render() == RED).all(axis=2).any()
    assert predicting.off_screen_at == 1  # the first time it left, kept for the line
    predicting.close()
