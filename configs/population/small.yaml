# Three demonstrators (trials and seed: the library's defaults): quick looks and tests.
demonstrators: 3
