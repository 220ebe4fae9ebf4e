"""UUV workbench: digital speed-gradient adaptive control of a 6-DOF UUV over delayed links.

The package turns the chapter "Stability Analysis of Nonlinear Discrete-Time Adaptive Control
Systems with Large Dead-Times" (Jordán & Bustamante style) into a design-and-analysis tool.
Equation numbers in docstrings refer to that chapter (``shared/seed-paper.md``); grep
``eq. (40)`` to find where an equation lives.

Data flow (one source of truth, see DESIGN.md section 1)::

    params / specs (validated data)  ->  vehicle, regressor, predictor, functional, controller
    (CasADi builders)  ->  plant, closed_loop (one per-sample Function, mapaccum)  ->  results
"""

__version__ = "0.1.0"
