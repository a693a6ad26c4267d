"""The README's tour runs as written and its two commands are the ones CI uses."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_tour_runs():
    code = re.search(r"## A short tour\n\n```python\n(.*?)```", README, re.S).group(1)
    scope: dict = {}
    exec(compile(code, "README tour", "exec"), scope)
    assert abs(float(scope["H"][: scope["sphere"][0].shape[0]].mean()) - 0.5) < 5e-3
    assert scope["V"].grad is not None and bool(scope["V"].grad.isfinite().all())


def test_ci_runs_the_readme_test_command():
    blocks = re.findall(r"```bash\n(.*?)\n```", README, re.S)
    assert len(blocks) == 2
    assert blocks[1] in (ROOT / ".ci" / "run").read_text()
