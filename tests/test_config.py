"""``torchsurf.config``: ``--set`` assignments."""

import pytest

from torchsurf.config import parse_assignment
from torchsurf.errors import InputError


@pytest.mark.parametrize("text, value", [("tol=1e-5", 1e-5), ("T=2E3", 2000.0), ("T=1.0e5", 1e5), ("lam=0.5", 0.5), ("max_iter=7", 7),
                                         ("line_search=false", False), ("weights=cotan", "cotan"),
                                         ("n_eigs=null", None), ("name=inf", "inf")])
def test_values_are_yaml_scalars_with_floats_in_any_notation(text, value):
    key, parsed = parse_assignment(text)
    assert key == text.split("=")[0] and parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize("text", ["lam", "=3", " =3"])
def test_malformed_assignments_are_refused(text):
    with pytest.raises(InputError, match="--set expects key=value"):
        parse_assignment(text)


def test_choice_and_positive_checks_name_the_field():
    from types import SimpleNamespace

    from torchsurf.config import check_choices, check_positive

    p = SimpleNamespace(solver="lu", tau=0.0, h=1.0)
    check_positive(p, ("h",), "demo")
    with pytest.raises(InputError, match=r"^demo parameter solver must be one of \('cg', 'direct'\), got 'lu'$"):
        check_choices(p, {"solver": ("cg", "direct")}, "demo")
    with pytest.raises(InputError, match=r"^demo parameter tau must be > 0, got 0.0$"):
        check_positive(p, ("h", "tau"), "demo")
