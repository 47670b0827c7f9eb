# Three demonstrators, two trials: quick looks and tests.
demonstrators: 3
trials: 2
seed: 0
