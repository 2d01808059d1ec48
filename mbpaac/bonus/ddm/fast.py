"""How the DDM runs fast: every choice that changes speed and not what is computed, in one place.

On a CPU the AE's convolutions run in oneDNN (AMX brgemm kernels in bf16 on an Intel Xeon
with AMX, AVX-512 or AVX2 in fp32 elsewhere; `ONEDNN_VERBOSE=1` names them). A profile of
one training minibatch (docs/performance.md: `python -m mbpaac.bench.ddm_step --profile`)
found the time outside the kernels, and these remove it:

- `ConvTranspose2d`: oneDNN's backward of a transposed convolution with a bias spends as
  long on the bias gradient (a sum over the output) as on the weight gradient; the bias is
  added after the kernel, where autograd's sum is cheap. Not done for `nn.Conv2d`, whose
  fused bias is the faster of the two, nor on a GPU. The last deconv (1 output channel)
  runs in sub-pixel form (4 channels at stride 1, then `pixel_shuffle`): 1.5x faster.
- `adam`: the fused Adam (one kernel over all of a model's parameters, where the default
  runs a dozen element-wise passes per step); its arithmetic is the same to float rounding.
- `to_device`: channels-last activations on a CPU, oneDNN's native layout, so no layout
  conversion runs between layers.
- the allocator: `mbpaac.run.cpu.tune_allocator` (every activation from reused heap pages).
- the MC-dropout std: two passes over the samples (`ddm.bonuses.uncertainty_bonus`).

Tried and left out, with the profile's reasons in docs/performance.md: the 1-channel first
conv and last deconv as a matmul over im2col patches (`unfold`/`fold` cost more than the
kernels they replace), the first conv in sub-pixel form (`pixel_unshuffle`: its copy eats
the gain), inference mode for the no-grad encodes (no gain over no_grad), and
torch.compile of the AE's step (inductor's CPU code was slower than oneDNN's kernels).
"""
from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


class ConvTranspose2d(nn.ConvTranspose2d):
    """nn.ConvTranspose2d (same parameters, init and state dict) that runs faster on a CPU:
    the bias added after the kernel, and a 1-channel output (CD's last layer) in sub-pixel
    form, a stride-1 transposed convolution to s^2 channels then `pixel_shuffle`, which is
    the same sum with the kernel's taps regrouped (4 output channels fit AMX tiles better
    than 1)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.device.type != "cpu" or self.bias is None or self.groups != 1:
            return super().forward(x)
        if self._sub_pixel():
            # w[i, c, s*ky + dy, s*kx + dx] -> w'[i, c*s*s + dy*s + dx, ky, kx]
            (s, _), (k, _) = self.stride, self.kernel_size
            i, c, m = self.in_channels, self.out_channels, k // s
            w = self.weight.view(i, c, m, s, m, s).permute(0, 1, 3, 5, 2, 4)
            y = F.pixel_shuffle(F.conv_transpose2d(x, w.reshape(i, c * s * s, m, m)), s)
        else:
            y = F.conv_transpose2d(x, self.weight, None, self.stride, self.padding,
                                   self.output_padding, self.groups, self.dilation)
        return y + self.bias.to(y.dtype)[:, None, None]

    def _sub_pixel(self) -> bool:
        """One output channel, a square kernel that the stride divides, nothing else set."""
        (s, s2), (k, k2) = self.stride, self.kernel_size
        return (self.out_channels == 1 and s == s2 and k == k2 and k % s == 0
                and self.padding == (0, 0) and self.dilation == (1, 1)
                and self.output_padding == (0, 0))


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel (CPU and CUDA); torch's default elsewhere. The CPU kernel
    walks a parameter and its gradient in storage order, so a gradient whose strides differ
    from its channels-last weight's would update the wrong elements (on CUDA it raises,
    pytorch/pytorch#106951): a pre-step hook copies such a gradient into its weight's layout."""
    params = list(params)
    device = params[0].device.type
    opt = torch.optim.Adam(params, lr=lr, fused=True if device in ("cpu", "cuda") else None)
    opt.register_step_pre_hook(_grads_in_weight_layout)
    return opt


def _grads_in_weight_layout(opt: torch.optim.Optimizer, args, kwargs) -> None:
    for group in opt.param_groups:
        for p in group["params"]:
            if p.grad is not None and p.grad.stride() != p.stride():
                p.grad = torch.empty_like(p).copy_(p.grad)


def to_device(module: nn.Module, device: torch.device) -> nn.Module:
    """`module` on `device`, in channels-last memory format on a CPU."""
    module = module.to(device)
    return module.to(memory_format=torch.channels_last) if device.type == "cpu" else module
