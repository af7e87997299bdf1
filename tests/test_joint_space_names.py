"""A model's joint-space quantities by name (``model.joint_space(sig).G``), the index form kept.

Catches: a field bound to another output (G read as C, the names shifted by one), the
``sig`` shorthand calling the function with the signals in another order, and the old
tuple form (``[6]``, unpacking ``[:7]``, ``name_out()``) broken for code written before.
"""

import casadi as ca
import numpy as np
import pytest

from apfc import Signals
from apfc.joint_space import JointSpace, JointSpaceFunction
from apfc.model import builtin_models, load


@pytest.mark.parametrize("name", builtin_models())
def test_every_field_is_the_output_of_its_name_and_the_index_form_still_works(name):
    """At a random point of every built-in, each field equals the CasADi function's output
    of the same name, the tuple's entries equal the fields in order, and the signals
    shorthand gives the same numbers as the four arguments."""
    model = load(name)
    rng = np.random.default_rng(7)
    q, qdot = rng.uniform(0.1, 0.5, model.n), rng.uniform(-1, 1, model.n)
    p, s = model.params(), np.ones(len(model.switches))
    raw = model.joint_space.function.call({"q": q, "qdot": qdot, "p": p, "s": s})
    js = model.joint_space(q, qdot, p, s)
    assert isinstance(js, JointSpace) and model.joint_space.name_out() == list(JointSpace._fields)
    for field in JointSpace._fields:
        assert np.array_equal(np.array(getattr(js, field)), np.array(raw[field])), field
    assert np.array_equal(np.array(js[6]), np.array(js.G)) and len(js[:7]) == 7
    sig = Signals(t=ca.DM(0), q=q, qdot=qdot, F=0, F_d=0, xc=0, p=p, s=s)
    by_sig = model.joint_space(sig)
    assert all(np.array_equal(np.array(a), np.array(b)) for a, b in zip(by_sig, js, strict=True))


def test_a_function_with_other_outputs_is_refused_in_one_line():
    """A joint_space function generated with other outputs (an older or foreign module) is
    one line saying to regenerate, not fields silently bound to the wrong outputs."""
    x = ca.SX.sym("x")
    f = ca.Function("joint_space", [x], [x, 2 * x], ["q"], ["x", "J"])
    with pytest.raises(ValueError, match="regenerate it") as err:
        JointSpaceFunction(f)
    assert "\n" not in str(err.value)
