"""Prefect flows and deployments: thin wrappers that wire the pure stage functions of ``edgegrasp``.

Flows arrive with the stages (workspace analysis, capture, calibration, perception, planning,
execution); no library module imports this package.
"""
