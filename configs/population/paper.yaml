# The paper's study: nine demonstrators (seeds), two trials per constraint each.
demonstrators: 9
trials: 2
seed: 0
