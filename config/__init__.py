"""rths.config: what a user writes down, read and validated in one place.

``loader``      one TOML loader and one validation-error formatter for every file a user writes
``definition``  test definitions: one TOML file says what a hybrid test is, for every site
``campaign``    campaign files: the axes of many benchmark runs (``rths campaign`` runs them)
``registry``    the structure kinds a definition names, resolved to the plug-ins that serve them
``multisite``   tests with several experimental sites: the named labs, their ids and the view each lab runs
"""
