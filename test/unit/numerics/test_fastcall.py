"""In-place calls of CasADi Functions: the same numbers as a plain call, in bound buffers."""

import casadi as ca
import numpy as np
from p3at_nmpc.numerics.fastcall import BufferedFunction, FUNCTION_OPTIONS
import pytest


def _function(options=None):
    x = ca.SX.sym('x', 3)
    a = ca.SX.sym('a', 2, 3)
    return ca.Function('f', [x, a], [a @ x, a.T, ca.diag(x), ca.dot(x, x)], ['x', 'a'],
                       ['ax', 'at', 'dx', 'xx'], options or {})


def test_results_are_a_plain_call_s_in_column_major_order():
    fn = BufferedFunction(_function())
    x = np.array([1.0, -2.0, 0.5])
    a = np.arange(6.0).reshape(2, 3)
    fn.args[0][:] = x
    fn.args[1][:] = a.ravel(order='F')  # column-major, as CasADi stores matrices
    fn.run()
    np.testing.assert_allclose(fn.res[0], a @ x)
    np.testing.assert_allclose(fn.res[1], a.T.ravel(order='F'))
    np.testing.assert_allclose(fn.res[3], [x @ x])
    plain = _function()(x, a)
    for got, want in zip(fn.res, plain):
        np.testing.assert_allclose(got, np.asarray(ca.DM(want).nonzeros()))


def test_buffers_hold_the_nonzeros_only_and_stay_bound():
    fn = BufferedFunction(_function())
    assert [len(a) for a in fn.args] == [3, 6]
    assert [len(r) for r in fn.res] == [2, 6, 3, 1]  # diag(x): three nonzeros, not nine
    res = fn.res[2]
    for value in (1.0, 7.0):
        fn.args[0][:] = value
        fn.run()
        assert fn.res[2] is res and np.all(res == value)  # written in place
    fn.args[0] = np.full(3, 99.0)  # rebinding is not an input: the bound buffer still is
    fn.run()
    assert np.all(fn.res[2] == 7.0)


def test_the_per_sample_options_give_the_same_numbers():
    x, a = np.array([0.3, 0.2, -0.1]), np.linspace(-1.0, 1.0, 6).reshape(2, 3)
    plain, fused = BufferedFunction(_function()), BufferedFunction(_function(FUNCTION_OPTIONS))
    for fn in (plain, fused):
        fn.args[0][:] = x
        fn.args[1][:] = a.ravel(order='F')
        fn.run()
    for p, f in zip(plain.res, fused.res):
        np.testing.assert_allclose(f, p, rtol=1e-15)
    assert FUNCTION_OPTIONS == {'cse': True}


def test_a_failing_function_raises_runtime_error():
    x = ca.MX.sym('x')
    fn = BufferedFunction(ca.Function('checked', [x], [2 * x.attachAssert(x > 0, 'x > 0')]))
    fn.args[0][:] = 1.0
    fn.run()
    assert fn.res[0][0] == 2.0
    fn.args[0][:] = -1.0
    with pytest.raises(RuntimeError):
        fn.run()
