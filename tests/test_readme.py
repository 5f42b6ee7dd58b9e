"""The README's Python snippet, run from the README text itself, does what it says."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from mjhover.insect.resolved import reference_velocity

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_snippet() -> str:
    text = README.read_text(encoding="utf-8")
    after = text[text.index("From Python:"):]
    return re.search(r"```python\n(.*?)```", after, flags=re.S).group(1)


def test_the_readme_snippet_flies_from_the_limit_cycle(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(readme_snippet(), "README.md", "exec"), namespace)
    flight, hover, spec = namespace["flight"], namespace["hover"], namespace["spec"]
    c = flight.columns
    # the start is the cycle's phase-0 state, nudged by u+ = 0.01
    assert np.isclose(c["u_m_s"][0], hover.state["u"] + 0.01 * reference_velocity(spec))
    assert np.isclose(c["theta_rad"][0], hover.state["theta"])
    assert flight.wingbeats == 10
    # on the cycle the body barely moves in 10 wingbeats; from rest with the body-fixed trim
    # it pitches by about 19 deg and drifts about 50 mm
    assert np.degrees(np.max(np.abs(c["theta_rad"]))) < 8.0
    assert np.max(np.abs(c["x_mm"])) < 0.5 * spec.body.length_mm
    assert (tmp_path / "flight.npz").stat().st_size > 0
    assert "wingbeats" in capsys.readouterr().out
