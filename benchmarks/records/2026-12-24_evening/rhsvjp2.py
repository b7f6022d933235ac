# the barrier's tangent through a dot with a 1x1 identity: a dot in both directions (jvp and its transpose)
import sys
import jax, jax.numpy as jnp
from hyriso_jax import _unrolled as U
variant = sys.argv[1]
if variant == "dot":
    def _dot_stacked(*xs):
        st = jnp.stack(xs)
        flat = st.reshape(-1, 1)
        out = jax.lax.dot_general(flat, jnp.ones((1, 1), st.dtype), (((1,), (0,)), ((), ()))).reshape(st.shape)
        return tuple(out[k] for k in range(len(xs)))
    @U._barrier.defjvp
    def _jvp(primals, tangents):
        return U._barrier(*primals), _dot_stacked(*tangents)
import os
exec(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "rhsvjp.py")).read())
