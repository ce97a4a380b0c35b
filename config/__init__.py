"""rths.config: what a user writes down, read and validated in one place.

``definition``  test definitions: one TOML file says what a hybrid test is, for every site
"""
