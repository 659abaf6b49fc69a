"""The README's frame example runs as written, and its condensed solution matches the full one."""

import pathlib

import numpy as np

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_frame_example_runs_and_agrees_with_the_full_model():
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## Chassis models"):]
    start = section.index("```python") + len("```python")
    code = section[start:section.index("```", start)]
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    # Modes to 3x the top of the sweep: the truncated basis is within a few per mille of the
    # physical direct solution.
    assert scope["basis"].frequencies.max() <= 300.0
    assert scope["error"] < 1e-2
    assert np.isfinite(scope["full"].outputs).all()
