"""The Section V reproduction behind ``owmr reproduce``, one module per job.

- :mod:`.runner`: the scenarios (tasks), the controller rows and the batched closed-loop runs
- :mod:`.metrics`: the numbers of one run (energy index, internal force, errors, settling,
  the share above the friction cone)
- :mod:`.current_force`: the IFC fed the true force at the current torque (the algebraic
  loop solved exactly)
- :mod:`.claims`: the paper's claims as data (:class:`~.claims.Claim`), evaluated by one loop
- :mod:`.loose_ends`: measurements of the places where the paper leaves a choice open
- :mod:`.convergence`: each metric across control periods
- :mod:`.figures`: the Fig. 3 / Fig. 4 layouts
- :mod:`.report`: ``reproduction.md`` from the run's JSON (numbers only from the run)

The CLI (``add_parser``, ``main``) and the orchestration (``reproduce``) stay in
:mod:`baselines.reproduce`.
"""
