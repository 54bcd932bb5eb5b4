"""`rlocs ablate`: the paper's tables from table specs (recipes/tables/*.yaml).

``spec`` (the YAML models) → ``plan`` (recipes resolved per dataset, cells) → ``runner``
(each cell through the ``cells`` evaluator of its metric kind, maps and runs shared through
the ``workspace``) → ``table`` (text, Markdown, CSV, JSON, LaTeX). See docs/ablation.md.
"""
