"""autograd.Functions that run under torch.func transforms and cost nothing extra in eager calls.

torch.func (``grad``, ``vmap``: TorchRL's functional losses, differentiable estimators, critic ensembles) runs
an ``autograd.Function`` only in its ``setup_context`` form, and torch binds such a Function's arguments with
``inspect.signature`` on every ``apply``: measured here, 25-30 us a call against 7 us for the ``ctx``-first
form, which the paper protocol's batch-1 decisions and the torch LIF loop (40 surrogate calls a forward) feel.
A :class:`TransformableFunction` is written once in the ``setup_context`` form; :meth:`~TransformableFunction.call`
takes it under a transform or ``torch.compile`` and, otherwise, a ``ctx``-first twin built from the same three
methods.
"""

from __future__ import annotations

import torch


class TransformableFunction(torch.autograd.Function):
    """Subclass with static ``forward(*args)``, ``setup_context(ctx, inputs, output)`` and ``backward``; call
    it as ``Cls.call(*args)`` (every argument positional)."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        cls._eager = _ctx_first_twin(cls)

    @classmethod
    def call(cls, *args):
        # torch.compile traces the setup_context form (the argument binding costs nothing in a compiled graph)
        if torch._C._are_functorch_transforms_active() or torch.compiler.is_compiling():
            return cls.apply(*args)
        return cls._eager.apply(*args)


def _ctx_first_twin(cls) -> type:
    """The same Function in the ``ctx``-first form: its forward runs ``cls.forward`` then ``cls.setup_context``
    on the same ctx (what the ``setup_context`` form does, without binding the arguments again)."""

    def forward(ctx, *args):
        output = cls.forward(*args)
        cls.setup_context(ctx, args, output)
        return output

    def backward(ctx, *grads):
        return cls.backward(ctx, *grads)

    methods = {"forward": staticmethod(forward), "backward": staticmethod(backward), "__doc__": cls.__doc__}
    return type(f"{cls.__name__}Eager", (torch.autograd.Function,), methods)
