"""`freehorizon reproduce`: every experiment as a part of one report, the paper's number, ours,
their ratio and a verdict.

- :mod:`~freehorizon.reproduce.steps`: :class:`Part` (name, title, ``run``, ``config``,
  ``missing``, ``code``), :class:`PartResult`, and :class:`Steps`, which runs a part's steps in its
  results folder so a killed part resumes at its first unfinished step and a complete one is
  replayed from its stored step data.
- one module per part, each defining ``config(quick)``, ``run(quick, out, progress)`` and
  ``PART``: :mod:`car`, :mod:`mpc`, :mod:`theory`, :mod:`fish`, :mod:`fish_box`,
  :mod:`disturbance`, :mod:`limits`, :mod:`swimmer`, :mod:`maps` (the MuJoCo parts share
  :mod:`sweeps`);
  :mod:`~freehorizon.reproduce.parts` holds the registry ``PARTS``, in the report's order.
- :mod:`~freehorizon.reproduce.references`: the numbers compared with (the paper's, the authors'
  code's, this project's documented ones) and the rule each is judged by;
  :mod:`~freehorizon.reproduce.verdicts`: :class:`Row` and ``compare``.
- :mod:`~freehorizon.reproduce.stamps`: the code a part's stored results come from (a hash of
  the source it runs); :mod:`~freehorizon.reproduce.plan`: what a run does with each stored part
  (compute, replay, redo, touch, or refuse it as stale).
- :mod:`~freehorizon.reproduce.render`: ``report.md`` and ``report.html``.

This package imports none of its modules: a part's code stamp covers the packages its code
imports, with their ``__init__``, so the parts stay independent of each other.
"""
