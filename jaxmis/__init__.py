"""jaxmis: optimal multiple importance sampling in JAX."""
