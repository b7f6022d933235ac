import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
f = lambda a, b, c: a * b + c
x = jnp.asarray(1 + 2.0**-30); c = jnp.asarray(-(1 + 2.0**-29))
print(float(jax.jit(f)(x, x, c)), "fma gives", 2.0**-60)
