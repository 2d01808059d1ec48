"""RMSProp with TensorFlow 1's semantics, the optimiser Appendix B names.

TF1's `tf.train.RMSPropOptimizer` (momentum 0) differs from `torch.optim.RMSprop` twice:
the mean square starts at 1, not 0, and eps sits inside the square root:
    ms    <- alpha * ms + (1 - alpha) * g^2          (ms_0 = 1)
    theta <- theta - lr * g / sqrt(ms + eps)
torch's `lr * g / (sqrt(ms) + eps)` with ms_0 = 0 takes ~10x larger steps in the first
updates at eps = 0.1 and ~3x larger in steady state for small gradients.
"""
from __future__ import annotations

import torch


class TFRMSprop(torch.optim.Optimizer):
    def __init__(self, params, lr: float, alpha: float = 0.99, eps: float = 0.1):
        if lr < 0 or eps < 0 or not 0.0 <= alpha < 1.0:
            raise ValueError(f"bad RMSProp settings lr={lr}, alpha={alpha}, eps={eps}")
        super().__init__(params, dict(lr=lr, alpha=alpha, eps=eps))

    @torch.no_grad()
    def step(self, closure=None):
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            params = [p for p in group["params"] if p.grad is not None]
            if not params:
                continue
            grads = [p.grad for p in params]
            squares = []
            for p in params:
                state = self.state[p]
                if not state:
                    state["square_avg"] = torch.ones_like(p, memory_format=torch.preserve_format)
                squares.append(state["square_avg"])
            # ms <- alpha ms + (1 - alpha) g^2; theta <- theta - lr g / sqrt(ms + eps), fused
            torch._foreach_mul_(squares, group["alpha"])
            torch._foreach_addcmul_(squares, grads, grads, value=1.0 - group["alpha"])
            denom = torch._foreach_add(squares, group["eps"])
            torch._foreach_sqrt_(denom)
            torch._foreach_addcdiv_(params, grads, denom, value=-group["lr"])
        return loss


# Registered in mbpaac/registry.py: name -> (params, cfg) -> optimiser
def rmsprop_tf(params, cfg: dict) -> TFRMSprop:
    return TFRMSprop(params, cfg["lr"], cfg["rms_alpha"], cfg["rms_eps"])


def rmsprop_torch(params, cfg: dict) -> torch.optim.RMSprop:
    return torch.optim.RMSprop(params, lr=cfg["lr"], alpha=cfg["rms_alpha"], eps=cfg["rms_eps"])
