"""User-facing errors.

Every error a user can cause (bad parameters, bad signatures, bad run files,
a solver that did not converge) is a :class:`VdbvpError`. Its message names
what was wrong and what to do; the CLI prints it on one line and exits with 2.
"""


class VdbvpError(Exception):
    """Base class of errors whose message is meant for the user."""


class ParameterError(VdbvpError, ValueError):
    """A parameter is missing, unknown, not a number or outside its domain."""


class SignatureError(VdbvpError, ValueError):
    """A signature is inconsistent with the hybrid system."""


class ModelError(VdbvpError, ValueError):
    """A hybrid-system definition is inconsistent."""


class SimulationError(VdbvpError, RuntimeError):
    """The simulator could not find what was asked (e.g. no periodic orbit)."""


class SolverError(VdbvpError, RuntimeError):
    """A numerical solve did not converge; never returned as a result.

    ``result`` is a :class:`vdbvp.solvers.Result`, ``stats`` IPOPT's figures.
    """

    def __init__(self, message, result=None, stats=None):
        super().__init__(message)
        self.result, self.stats = result, stats or {}
