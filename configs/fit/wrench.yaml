method: wrench
restarts: 8
irls_iterations: 10
irls_exponent: 1.0
