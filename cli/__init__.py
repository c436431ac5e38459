"""The ``cpesfa`` command line (installed as ``sb3_cpesfa_cli``): a thin Typer layer over
:mod:`sb3_cpesfa.experiment`."""
