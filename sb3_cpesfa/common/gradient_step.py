"""One gradient step of an algorithm, written once and run eagerly or as a ``torch.compile`` program.

An algorithm writes its step as one function of tensors, ``step(steps, *inputs)``, that minimises
each of its losses through ``steps.minimize`` (a :class:`Steps`). :class:`GradientStep` runs it:

* **eagerly** (the default): ``minimize`` is autograd's ``backward`` and the optimizer's own
  ``step``, as in SB3;
* **compiled**: ``minimize`` takes the gradients by ``torch.func`` and steps Adam by PyTorch's
  functional ``adam`` on the optimizer's own state, so that the whole step is one graph that
  ``torch.compile(fullgraph=True)`` turns into one inductor program.

An algorithm's ``compile_update`` option chooses: ``True``, ``False``, or ``"auto"`` (the default of the
algorithms that have it), which :func:`resolve_compile` decides at each ``learn``: compiled on the CPU
for a ``learn`` of at least :data:`AUTO_COMPILE_STEPS` gradient steps when inductor's C++ compiler is
there and the model's options allow it, eager otherwise.

Both run the same function, so a loss or a target is written once. The compiled step computes the
eager update up to float rounding (compiled code sums in other orders and fuses operations).
Compiling takes tens of seconds, at the first step of each program key (e.g. the number of library
policies a step fits): this module's logger (``sb3_cpesfa.common.gradient_step``) says so at ``INFO``.
PyTorch keeps the compiled kernels and graphs in its on-disk cache (``TORCHINDUCTOR_CACHE_DIR``), so a
later run of the same code and shapes builds its programs in seconds.
"""

from __future__ import annotations

import logging
import os
import shutil
import time
import types
from collections.abc import Callable, Hashable, Iterable, Sequence
from typing import Any

import torch as th
from torch import nn
from torch.func import functional_call, grad_and_value
from torch.optim.adam import adam

from sb3_cpesfa.common.utils import frozen

logger = logging.getLogger(__name__)

Params = dict[str, th.Tensor]
#: A loss to minimise: given the tensors to differentiate by name (``None``: the live parameters),
#: the loss and what else it computes.
Objective = Callable[[Params | None], tuple[th.Tensor, Any]]

#: The ``torch.compiler`` function that drops dynamo's guards on the networks' modules (recent PyTorch
#: versions have it; without it ``compile_update`` is refused).
GUARD_FILTER = "skip_guard_on_all_nn_modules_unsafe"


#: The values of an algorithm's ``compile_update`` option.
COMPILE_SETTINGS = (True, False, "auto")
#: ``compile_update="auto"`` compiles a ``learn`` of at least this many gradient steps: building the
#: programs takes about half a minute with PyTorch's cache cold, which a step that is some 3 ms faster
#: earns back in about as many steps (docs/benchmarks.md, "Building the compiled step").
AUTO_COMPILE_STEPS = 10_000


def compiler_missing() -> str | None:
    """
    Why inductor could not build CPU kernels here: the C++ compiler it would call (``CXX``, else
    inductor's ``cpp.cxx`` setting) is not on the ``PATH``.

    :return: The reason, or ``None`` when the compiler is there.
    """
    from torch._inductor import config

    names = [os.environ["CXX"]] if os.environ.get("CXX") else [c for c in config.cpp.cxx if c]
    if any(shutil.which(name) for name in names):
        return None
    return f"no C++ compiler for inductor ({' or '.join(names) or 'none configured'} not found)"


def resolve_compile(
    setting: object, device: th.device, gradient_steps: int, refusal: Callable[[], str | None]
) -> bool:
    """
    Whether a ``learn`` runs the compiled step.

    :param setting: The model's ``compile_update``: ``True``, ``False`` or ``"auto"``.
    :param device: The model's device (``"auto"`` compiles on the CPU only).
    :param gradient_steps: The gradient steps the ``learn`` will take.
    :param refusal: Why the model's options rule the compiled step out (``None``: they do not).
    :return: ``setting`` itself when it is ``True`` or ``False``; for ``"auto"``, whether every
        condition holds: the CPU, at least :data:`AUTO_COMPILE_STEPS` steps, no refusal, a C++ compiler.
    """
    if setting != "auto":
        return bool(setting)
    return (
        device.type == "cpu"
        and gradient_steps >= AUTO_COMPILE_STEPS
        and refusal() is None
        and compiler_missing() is None
    )


class CompileUpdateError(RuntimeError):
    """``torch.compile`` could not build the ``compile_update`` program (e.g. no C++ compiler for
    inductor); the message says what failed. :class:`GradientStep` logs it as one warning and steps
    eagerly from then on."""


def adam_step(
    optimizer: th.optim.Optimizer,
    group_index: int,
    lr: th.Tensor,
    params: list[th.Tensor],
    grads: list[th.Tensor],
) -> None:
    """
    PyTorch's functional Adam on ``params`` (of parameter group ``group_index``) with ``optimizer``'s
    hyperparameters and state; while compiling, as ``capturable`` (bias corrections from the step
    tensors, no ``.item()``). The steps are then counted in float64 copies (float32 where the device
    has none), as the eager Adam computes its bias corrections in double precision.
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


def refusal(optimizers: Iterable[th.optim.Optimizer | None]) -> str | None:
    """
    Why a compiled step cannot compute a model's update with these optimizers (or this PyTorch).

    :param optimizers: The model's optimizers (``None`` entries are skipped).
    :return: The reason, or ``None`` when it can.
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
        for group in optimizer.param_groups:
            if group["amsgrad"] or group["maximize"] or group["weight_decay"] != 0.0:
                return "the compiled step computes Adam without amsgrad, maximize or weight decay"
    return None


def clip_by_total_norm(grads: list[th.Tensor], max_norm: float) -> list[th.Tensor]:
    """
    ``torch.nn.utils.clip_grad_norm_`` as a function: every gradient scaled by
    ``min(1, max_norm / (‖g‖₂ + 1e-6))``, ‖g‖₂ the norm of all of them together.
    """
    total = th.linalg.vector_norm(th.stack([th.linalg.vector_norm(g) for g in grads]))
    scale = th.clamp(max_norm / (total + 1e-6), max=1.0)
    return [g * scale for g in grads]


class Steps:
    """
    How a step function minimises its losses: eagerly (autograd, the optimizers' ``step``) or
    functionally (``torch.func`` gradients, :func:`adam_step`), the latter inside a compiled program.

    :param module: The module whose parameters the step's objectives read by name (``call``).
    :param functional: Take the functional path.
    :param rates: With ``functional``, each optimizer with its learning rate per parameter group, as tensors.
    """

    def __init__(
        self,
        module: nn.Module,
        functional: bool,
        rates: list[tuple[th.optim.Optimizer, list[th.Tensor]]] | None = None,
    ) -> None:
        self.module = module
        self.functional = functional
        self.rates = rates or []
        # functional_call's search for tied tensors walks the whole module on every call: only where
        # the module has any.
        named = [
            *module.named_parameters(remove_duplicate=False),
            *module.named_buffers(remove_duplicate=False),
        ]
        self._tied = len({id(t) for _, t in named}) < len(named)

    def call(self, params: Params | None, *args: Any) -> Any:
        """The module on ``args``, with ``params`` in place of its parameters of those names."""
        if params is None:
            return self.module(*args)
        return functional_call(self.module, params, args, strict=False, tie_weights=self._tied)

    def minimize(
        self,
        optimizer: th.optim.Optimizer,
        params: Params,
        objective: Objective,
        max_grad_norm: float | None = None,
        through: Params | None = None,
    ) -> tuple[th.Tensor, Any]:
        """
        One optimizer step on ``objective``'s loss over ``params``.

        :param optimizer: The optimizer of ``params`` (its hyperparameters and state are used).
        :param params: The tensors to train, by name.
        :param objective: The loss (and its auxiliary output) of the tensors.
        :param max_grad_norm: Clip the gradients to this total norm first (as SB3's DQN).
        :param through: Parameters the loss goes through but does not train (the actor's loss through
            the critic): eagerly they record no gradient meanwhile.
        :return: The loss (without gradient) and the objective's auxiliary output.
        """
        tensors = list(params.values())
        if not self.functional:
            with th.enable_grad():
                if through:
                    with frozen(list(through.values())):
                        loss, aux = objective(None)
                else:
                    loss, aux = objective(None)
            optimizer.zero_grad()
            # The loss reaches no other tensor that records a gradient (``through`` is frozen; the step
            # functions compute their targets and the other networks' inputs without gradient).
            loss.backward()
            if max_grad_norm is not None:
                th.nn.utils.clip_grad_norm_(tensors, max_grad_norm)
            optimizer.step()
            return loss.detach(), aux

        def differentiated(values: Params) -> tuple[th.Tensor, tuple[Any, ...]]:
            loss, aux = objective(values)
            return loss, (() if aux is None else (aux,))  # torch.func's auxiliary output holds tensors

        grads, (loss, auxiliary) = grad_and_value(differentiated, has_aux=True)(params)
        aux = auxiliary[0] if auxiliary else None
        gradients = [grads[name] for name in params]
        if max_grad_norm is not None:
            gradients = clip_by_total_norm(gradients, max_grad_norm)
        # Found by identity, not id(): inside a compiled program these run once, while tracing it.
        rates: list[th.Tensor] = []
        for opt, opt_rates in self.rates:
            if opt is optimizer:
                rates = opt_rates
        groups: list[int] = []
        for p in tensors:
            for index, param_group in enumerate(optimizer.param_groups):
                for q in param_group["params"]:
                    if p is q:
                        groups.append(index)
        for index in sorted(set(groups)):
            members = [k for k, g in enumerate(groups) if g == index]
            adam_step(
                optimizer, index, rates[index], [tensors[k] for k in members], [gradients[k] for k in members]
            )
        return loss, aux


StepFunction = Callable[..., Any]


class GradientStep:
    """
    An algorithm's step function, run eagerly or, with ``compiled``, as ``torch.compile`` programs
    (one per key, compiled at its first call). A compiled program needs every optimizer's Adam state,
    which the optimizer creates at its first eager step: until then the step runs eagerly.

    :param function: The step, ``function(steps, *inputs)`` (see the module docstring).
    :param module: The module whose parameters the step's objectives read (see :class:`Steps`).
    :param optimizers: The optimizers the step uses.
    :param compiled: Compile the step.
    :param name: What the step is, for the log lines of its compilation.
    :param describe: What the program of a key computes, for the same lines (default: the key).
    """

    def __init__(
        self,
        function: StepFunction,
        module: nn.Module,
        optimizers: Sequence[th.optim.Optimizer | None],
        compiled: bool,
        name: str,
        describe: Callable[[Hashable], str] | None = None,
    ) -> None:
        self.function = function
        self.module = module
        self.optimizers = [opt for opt in optimizers if opt is not None]
        self.compiled = compiled
        self.name = name
        self.describe = describe or (lambda key: f"({key})")
        #: Why ``torch.compile`` could not build a program (then every step runs eagerly), or ``None``.
        self.failed: str | None = None
        self._eager = Steps(module, functional=False)
        self._functional: Steps | None = None  # built at the first compiled step, its rates kept current
        self._programs: dict[Hashable, Callable[..., Any]] = {}
        self._rates: tuple[tuple[float, ...], list[tuple[th.optim.Optimizer, list[th.Tensor]]]] = ((), [])

    def _has_state(self, params: Iterable[th.Tensor] | None = None) -> bool:
        """Whether every optimizer has Adam's state for its parameters (or for ``params``)."""
        if params is not None:
            states = {p for opt in self.optimizers for p in opt.state}
            return all(p in states for p in params)
        return all(p in opt.state for opt in self.optimizers for g in opt.param_groups for p in g["params"])

    def __call__(self, key: Hashable, *inputs: Any, trained: Iterable[th.Tensor] | None = None) -> Any:
        """
        One step on ``inputs``.

        :param key: The program's key (inputs of another structure need a program of their own).
        :param inputs: The step function's inputs after ``steps``.
        :param trained: The tensors this step trains, when not every optimizer's parameter (their
            Adam state decides whether the compiled program can run).
        :return: What the step function returns.
        """
        if self.compiled and self.failed is None and self._has_state(trained):
            if self._functional is None:
                self._functional = Steps(self.module, functional=True)
            steps = self._functional
            steps.rates = self._rate_tensors()
            try:
                return self._run(key, steps, inputs)
            except CompileUpdateError as err:
                self.failed = str(err)
                logger.warning("%s; training goes on with the eager step (the same update)", err)
        return self.function(self._eager, *inputs)

    def _rate_tensors(self) -> list[tuple[th.optim.Optimizer, list[th.Tensor]]]:
        """The optimizers' learning rates as tensors, inputs of the program (a new rate compiles
        nothing new); the same tensors while the rates stay the same."""
        rates = tuple(float(g["lr"]) for opt in self.optimizers for g in opt.param_groups)
        if rates != self._rates[0]:
            tensors = [
                (opt, [th.as_tensor(float(g["lr"]), device=g["params"][0].device) for g in opt.param_groups])
                for opt in self.optimizers
            ]
            self._rates = (rates, tensors)
        return self._rates[1]

    def _program(self, key: Hashable) -> Callable[..., Any]:
        """
        The program of ``key``: ``function`` compiled with a code object of its own (torch.compile
        keeps its programs and its limit of recompilations per code object, and every model's program
        is another), dynamo's guards on the modules skipped, its kernels called from a C++ wrapper
        (inductor's ``cpp_wrapper``: less per-step overhead than the Python one).
        """
        program = self._programs.get(key)
        if program is None:
            code = self.function.__code__.replace()
            function = types.FunctionType(code, self.function.__globals__, self.function.__name__)
            options = {"guard_filter_fn": getattr(th.compiler, GUARD_FILTER), "cpp_wrapper": True}
            program = th.compile(function, fullgraph=True, dynamic=False, options=options)
            self._programs[key] = program
        return program

    def _run(self, key: Hashable, steps: Steps, inputs: tuple[Any, ...]) -> Any:
        """The program of ``key``, without autograd recording and distribution argument checks."""
        validate = th.distributions.Distribution._validate_args
        th.distributions.Distribution.set_default_validate_args(False)
        compiling = key not in self._programs
        what = f"{self.name} {self.describe(key)}"
        if compiling:
            logger.info("compile_update: compiling %s (once; it can take tens of seconds)", what)
        start = time.perf_counter()
        try:
            with th.no_grad():
                result = self._program(key)(steps, *inputs)
            if compiling:
                logger.info("compile_update: compiled %s in %.0f s", what, time.perf_counter() - start)
            return result
        except th._dynamo.exc.TorchDynamoException as err:  # e.g. no C++ compiler for inductor
            first_line = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise CompileUpdateError(
                f"compile_update: torch.compile could not build the gradient step ({first_line}; "
                "inductor needs a C++ compiler on the CPU)"
            ) from err
        finally:
            th.distributions.Distribution.set_default_validate_args(validate)
