"""Scenario suites: seeded (start, target) pairs per arm (:mod:`study.suites.suite`), the
report over them (:mod:`study.suites.report`, ``python -m study.suites.report``), the shifted
families (:mod:`study.suites.shifted`, ``python -m study.suites.shifted``) and the parameter
sensitivity on the tuning split (:mod:`study.suites.sensitivity`)."""
