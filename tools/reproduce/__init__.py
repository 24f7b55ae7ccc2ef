"""Reproduction of the paper's Sec. 5 (tables, figures, claims): ``reproduce-paper``.

Modules: :mod:`.specs` (declarative experiments and profiles), :mod:`.paper` (the paper's
numbers), :mod:`.plan` (scenarios, policies, hashes, keys), :mod:`.store` (the resumable
runs.csv), :mod:`.worker` / :mod:`.executors` / :mod:`.runner` (parallel execution, local
or Dask), :mod:`.claims` (each judged only on flights in which its event took place:
:mod:`.validity`), :mod:`.explain`, :mod:`.report`, :mod:`.plots`, :mod:`.stats`,
:mod:`.cli`. See docs/reproduce.md.
"""
