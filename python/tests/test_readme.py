"""Every example of python/README.md runs and prints what its comments say.

A block is a ```python fence with `print(` lines that end in `# expected output`; blocks
without such lines (the torch sketch) are not run. They run from the repository root, so
`configs/...` resolves as it does for a user working there.
"""

import contextlib
import io
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
ROOT = README.parent.parent


def examples():
    text = README.read_text()
    found = []
    for match in re.finditer(r"\n(#+ [^\n]*)\n(?:(?!\n#).)*?```python\n(.*?)```", text, re.S):
        heading, code = match.group(1), match.group(2)
        if any(line.lstrip().startswith("print(") and "  # " in line for line in code.splitlines()):
            found.append(pytest.param(code, id=heading.lstrip("# ").split("(")[0].strip()))
    return found


EXAMPLES = examples()


def test_every_public_function_has_an_example():
    code = "\n".join(p.values[0] for p in EXAMPLES)
    for name in ("ecbf_qp(", "ecbf_qp_vjp(", "u_min", "SafetyFilter(", ".filter(", ".backward(",
                 "simulate(", "train(", "evaluate(", "SafetyViolation"):
        assert name in code, name
    assert len(EXAMPLES) == 6


def test_the_first_example_is_short():
    assert len(EXAMPLES[0].values[0].strip().splitlines()) <= 12


@pytest.mark.parametrize("code", EXAMPLES)
def test_readme_example_prints_what_it_says(code, monkeypatch):
    monkeypatch.chdir(ROOT)
    expected = [line.rsplit("  # ", 1)[1].strip() for line in code.splitlines() if line.lstrip().startswith("print(")]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(README), "exec"), {})
    assert out.getvalue().splitlines() == expected


def test_the_root_readme_section_runs(monkeypatch):
    monkeypatch.chdir(ROOT)
    text = (README.parent / "README_SECTION.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    scope = {}
    exec(compile(code, "README_SECTION.md", "exec"), scope)
    assert scope["ep"]["violation"] is False and scope["info"]["active"].tolist() == [True]
