"""What every algorithm's opt-in ``compile_update`` shares: a gradient step as ``torch.compile`` programs.

An algorithm's program (:class:`CompiledProgram` subclass) writes its step once as a function of
tensors, with its gradients traced in by ``torch.func`` and its optimizers' Adam computed by
:func:`adam_step` on their own state; this module compiles it (one program per key the subclass
chooses, each with a code object of its own), runs it, and turns a failure to compile into one
:class:`CompileUpdateError`. :class:`CompileUpdateMixin` gives an algorithm the option.

Compiling a program takes tens of seconds, at the first step that needs it (a model's first gradient
step; in a later task, the first step that fits a library policy): the module's logger (``logging``,
``sb3_cpesfa.common.compiled_program``) says so at ``INFO`` when it starts and when it is done, and
``cpesfa train``'s progress display shows those lines.
"""

from __future__ import annotations

import logging
import time
import types
from collections.abc import Callable, Hashable, Iterable
from typing import Any, ClassVar

import torch as th
from torch.optim.adam import adam

from sb3_cpesfa.common.utils import check_flag

logger = logging.getLogger(__name__)

#: The ``torch.compiler`` function that drops dynamo's guards on the networks' modules (recent PyTorch
#: versions have it; without it the option is refused).
GUARD_FILTER = "skip_guard_on_all_nn_modules_unsafe"


class CompileUpdateError(RuntimeError):
    """``torch.compile`` could not build the ``compile_update`` program (e.g. no C++ compiler for
    inductor); the message says what failed and to train without the option."""


def adam_step(
    optimizer: th.optim.Optimizer,
    group_index: int,
    lr: th.Tensor,
    params: list[th.Tensor],
    grads: list[th.Tensor],
) -> None:
    """
    PyTorch's functional Adam on ``params`` (of parameter group ``group_index``) with ``optimizer``'s
    hyperparameters and state; compiled, as ``capturable`` (bias corrections from the step tensors:
    the program needs no ``.item()``), which eager PyTorch allows on a GPU only.

    Capturable, Adam computes its bias corrections ``1 - β**t`` in the step tensors' dtype, where
    the eager step computes them in double precision; in float32 ``1 - 0.999**t`` loses four to
    five digits in a model's first steps, and a fresh model's compiled run then parted from the
    eager one by 7e-3 of the largest parameter after 100 updates (7e-6 in double). So the steps
    are taken as float64 copies (float32 where the device has no float64) and written back. The
    copies are made on the parameters' device, as capturable Adam needs: a plain ``Adam`` (SB3's
    entropy-coefficient optimizer) keeps its step counts on the CPU whatever the parameters' device.
    """
    group = optimizer.param_groups[group_index]
    states = [optimizer.state[p] for p in params]
    capturable = th.compiler.is_compiling()
    beta1, beta2 = group["betas"]
    steps = [s["step"] for s in states]
    if capturable:
        device = params[0].device
        precise = th.float32 if device.type == "mps" else th.float64
        steps = [step.to(device=device, dtype=precise) for step in steps]
    adam(
        params, grads, [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states], [],
        steps, foreach=True, capturable=capturable, amsgrad=False,
        beta1=beta1, beta2=beta2, lr=lr if capturable else float(lr), weight_decay=0.0,
        eps=group["eps"], maximize=False,
    )  # fmt: skip
    if capturable:
        for state, step in zip(states, steps, strict=True):
            state["step"].copy_(step)


def refusal(optimizers: Iterable[th.optim.Optimizer | None], one_group: bool = True) -> str | None:
    """
    Why a program cannot compute a model's update with these optimizers (or this PyTorch), or ``None``.

    :param optimizers: The model's optimizers (``None`` entries are skipped).
    :param one_group: Whether each optimizer must have a single parameter group.
    """
    if not hasattr(th.compiler, GUARD_FILTER):
        return (
            f"this PyTorch ({th.__version__}) has no torch.compiler.{GUARD_FILTER}, which the program "
            "needs; install a newer PyTorch"
        )
    for optimizer in optimizers:
        if optimizer is None:
            continue
        if type(optimizer) is not th.optim.Adam:
            return f"the compiled step computes Adam, and an optimizer is {type(optimizer).__name__}"
        if one_group and len(optimizer.param_groups) != 1:
            return "the compiled step computes Adam over one parameter group per optimizer"
        for group in optimizer.param_groups:
            if group["amsgrad"] or group["maximize"] or group["weight_decay"] != 0.0:
                return "the compiled step computes Adam without amsgrad, maximize or weight decay"
    return None


class CompiledProgram:
    """
    A model's gradient step as ``torch.compile`` programs: a subclass defines ``_step`` (a function of
    tensors), ``_parts`` (the objects the program was built for) and ``reason_not_supported``, and
    runs its step through :meth:`_run`. Compilation happens at a key's first call (tens of seconds).

    :param model: The model.
    """

    def __init__(self, model: Any) -> None:
        self.model = model
        self._built_for = self._parts(model)
        # Dynamo's guards on the networks' modules cost more per call than the rest of the program's
        # Python: they are skipped, and serves() checks instead that the networks are the same objects
        # (their code and structure do not change while a model trains).
        self._compile_options: dict[str, str | int | bool | Callable[..., Any]] = {
            "guard_filter_fn": getattr(th.compiler, GUARD_FILTER)
        }
        self._programs: dict[Hashable, Callable[..., Any]] = {}
        self._rates: tuple[tuple[float, ...], list[th.Tensor]] = ((), [])

    def _parts(self, model: Any) -> tuple[Any, ...]:
        """The model's objects the program reads (its networks and optimizers)."""
        raise NotImplementedError

    def serves(self, model: Any) -> bool:
        """Whether this program was built for ``model`` as it is now (its networks and optimizers)."""
        return all(a is b for a, b in zip(self._built_for, self._parts(model), strict=True))

    @staticmethod
    def reason_not_supported(model: Any) -> str | None:
        """
        :param model: A model of the program's algorithm.
        :return: Why its update cannot be compiled, or ``None`` when it can.
        """
        raise NotImplementedError

    def _step(self, *args: Any) -> Any:
        """The gradient step, a function of tensors (compiled by :meth:`_program`)."""
        raise NotImplementedError

    def _program(self, key: Hashable) -> Callable[..., Any]:
        """
        The program for ``key`` (e.g. the number of library policies a step fits), compiled at its
        first call: one per key, each with a code object of its own (:meth:`_own_step`), so that keys
        that change while a model trains do not count against torch.compile's limit of recompilations.
        """
        program = self._programs.get(key)
        if program is None:
            options = self._compile_options
            program = th.compile(self._own_step(), fullgraph=True, dynamic=False, options=options)
            self._programs[key] = program
        return program

    def _rate_tensors(self, rates: tuple[float, ...]) -> list[th.Tensor]:
        """
        The learning rates as tensors on the model's device, inputs of the program (so that a new rate
        does not recompile it); the same tensors while the rates stay the same, so that a step makes
        none (on a GPU each would be a copy from the host).
        """
        if rates != self._rates[0]:
            self._rates = (rates, [th.as_tensor(rate, device=self.model.device) for rate in rates])
        return self._rates[1]

    def _describe(self, key: Hashable) -> str:
        """What the program of ``key`` computes, for the log line of its compilation."""
        return f"{type(self.model).__name__}'s gradient step ({key})"

    def _own_step(self) -> Callable[..., Any]:
        """
        :meth:`_step` bound to this instance with a code object of its own: torch.compile keeps its
        programs, and its limit of recompilations (8), per code object, and every model's program is
        another (its guards name the model's objects). With one code object for all, the ninth
        model of a process could not be compiled; with its own, each program is compiled once and
        freed with its model.
        """
        step = type(self)._step
        function = types.FunctionType(step.__code__.replace(), step.__globals__, step.__name__)
        return types.MethodType(function, self)

    def _run(self, key: Hashable, *args: Any) -> Any:
        """
        The program of ``key`` on ``args``, without autograd recording and without distribution
        argument checks (their data-dependent branches cannot be compiled).

        :raises CompileUpdateError: if torch.compile cannot build it.
        """
        validate = th.distributions.Distribution._validate_args
        th.distributions.Distribution.set_default_validate_args(False)
        compiling = key not in self._programs
        if compiling:
            what = self._describe(key)
            logger.info("compile_update: compiling %s (once; it can take tens of seconds)", what)
        start = time.perf_counter()
        try:
            with th.no_grad():
                result = self._program(key)(*args)
            if compiling:
                seconds = time.perf_counter() - start
                logger.info("compile_update: compiled %s in %.0f s", what, seconds)
            return result
        except th._dynamo.exc.TorchDynamoException as err:  # e.g. no C++ compiler for inductor
            first_line = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise CompileUpdateError(
                f"compile_update: torch.compile could not build the gradient step ({first_line}). "
                "Train without it (compile_update=False), or see PyTorch's torch.compile requirements "
                "(inductor needs a C++ compiler on the CPU)."
            ) from err
        finally:
            th.distributions.Distribution.set_default_validate_args(validate)


class CompileUpdateMixin:
    """
    The ``compile_update`` option of an algorithm: its gradient steps through a program of the class
    in :attr:`compiled_update_class`, built at the first step and again when the model's networks or
    optimizers are replaced (e.g. by ``load``).
    """

    #: The program's class for this algorithm.
    compiled_update_class: ClassVar[type[CompiledProgram]]
    compile_update: bool
    _compiled_update: CompiledProgram | None

    def _init_compile_update(self, compile_update: bool) -> None:
        """:raises ValueError: for a ``compile_update`` that is not ``True`` or ``False``."""
        self.compile_update = check_flag("compile_update", compile_update)
        self._compiled_update = None  # built at the first step that uses it

    def _check_compile_update(self) -> None:
        """:raises ValueError: if ``compile_update`` cannot compute this model's update."""
        reason = self.compiled_update_class.reason_not_supported(self)
        if reason is not None:
            raise ValueError(
                f"compile_update cannot be used here: {reason}. Turn it off (compile_update=False)."
            )

    def _compiled_gradient_step(self, *args: Any) -> Any:
        """
        The gradient step by the program, with ``compile_update``.

        :param args: The program's call's arguments (the replay sample, ...).
        :return: What the program's call returns; ``None`` when the caller takes the step eagerly
            (``compile_update`` off, or the optimizers have no Adam state yet).
        """
        if not self.compile_update:
            return None
        compiled = self._compiled_update
        if compiled is None or not compiled.serves(self):
            self._check_compile_update()
            compiled = self._compiled_update = self.compiled_update_class(self)
        return compiled(*args)  # type: ignore[operator]

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_compiled_update"]  # type: ignore[misc]
