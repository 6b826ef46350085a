"""Adam for the agent's networks, one minibatch step at a time, with the fused CPU kernel called directly.

Every network is trained with Adam (Kingma and Ba 2015) at ``Config.learning_rate`` (appendix).
On these small networks the per-call bookkeeping of ``torch.optim.Adam.step`` is a good part of a
step's cost, so :class:`AdamSteps`, after an optimiser's first step (``opt.step()``, which creates
its state), hands the fused kernel exactly the arguments ``Adam.step`` would: the same numbers,
bit for bit, without the bookkeeping around them.
"""

from __future__ import annotations

from typing import Iterable

import torch

__all__ = ["AdamSteps", "adam", "fused_state"]


def adam(params: Iterable[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    """Adam with the fused CPU kernel (a third of the per-step cost of the loop form here)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


class AdamSteps:
    """``steps(opt, loss)``: one Adam step of ``opt`` on ``loss``, returning the loss as a float."""

    def __init__(self):
        self._fused: dict[int, tuple | None] = {}  # id(optimiser) -> what the fused kernel is passed

    def __call__(self, opt: torch.optim.Optimizer, loss: torch.Tensor) -> float:
        for p in opt.param_groups[0]["params"]:
            p.grad = None
        loss.backward()
        fast = self._fused.get(id(opt))
        if fast is None or any(p.grad is None for p in fast[0]):
            opt.step()
            self._fused[id(opt)] = fused_state(opt)
        else:
            params, exp_avgs, exp_avg_sqs, steps, hyper = fast
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(params, [p.grad for p in params], exp_avgs, exp_avg_sqs, [], steps, amsgrad=False,
                               grad_scale=None, found_inf=None, **hyper)
        return loss.detach().item()

    def forget(self) -> None:
        """Drop the cached state tensors (after ``load_state_dict`` replaced the optimisers' own)."""
        self._fused.clear()


def fused_state(opt: torch.optim.Optimizer):
    """The tensors and hyperparameters ``Adam.step`` hands to ``torch._fused_adam_``, or None
    when this optimiser is not one the direct call reproduces (then ``opt.step()`` is used)."""
    if len(opt.param_groups) != 1 or not isinstance(opt, torch.optim.Adam):
        return None
    g = opt.param_groups[0]
    if (not g["fused"] or g["amsgrad"] or g["maximize"] or g["differentiable"] or g["capturable"]
            or g.get("decoupled_weight_decay", False) or isinstance(g["lr"], torch.Tensor)
            or getattr(opt, "grad_scale", None) is not None or getattr(opt, "found_inf", None) is not None):
        return None
    params = list(g["params"])
    if any(p.grad is None or p not in opt.state for p in params):
        return None
    st = [opt.state[p] for p in params]
    hyper = dict(lr=g["lr"], beta1=float(g["betas"][0]), beta2=float(g["betas"][1]),
                 weight_decay=g["weight_decay"], eps=g["eps"], maximize=False)
    return (params, [s["exp_avg"] for s in st], [s["exp_avg_sq"] for s in st], [s["step"] for s in st], hyper)
