"""The numba and PyTorch hash encodings agree in values and gradients; the fused Adam matches torch's;
denormals flush to zero on every thread."""

import platform

import pytest
import torch

from evonerf.nerf.encoding import HashEncoding, level_layout
from evonerf.nerf.optim import FusedAdam


def _pair(log2_table_size=12, finest=256):
    g = torch.Generator().manual_seed(0)
    fast = HashEncoding(8, 2, log2_table_size, 4, finest, generator=g)
    ref = HashEncoding(8, 2, log2_table_size, 4, finest, force_reference=True)
    fast.table.data.normal_(0.0, 0.1, generator=g)
    ref.table.data.copy_(fast.table.data)
    return fast, ref


def test_layout_has_dense_coarse_levels_and_hashed_fine_ones():
    scales, res, dense = level_layout(16, 17, 16, 2048)
    assert scales[0] == pytest.approx(15.0) and scales[-1] == pytest.approx(2047.0, rel=1e-4)
    assert dense[0] and not dense[-1]
    assert (res[dense].astype(float) ** 3 <= 2**17).all()


def test_fast_and_reference_agree_in_values_and_gradients():
    fast, ref = _pair()
    x = torch.rand(3000, 3, generator=torch.Generator().manual_seed(1))
    x = torch.cat([x, torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.0, 0.0, 0.5]])])
    xf, xr = x.clone().requires_grad_(True), x.clone().requires_grad_(True)
    assert fast.uses_kernels(xf) and not ref.uses_kernels(xr)
    yf, yr = fast(xf), ref(xr)
    torch.testing.assert_close(yf, yr, atol=1e-5, rtol=1e-4)
    w = torch.randn(yf.shape, generator=torch.Generator().manual_seed(2))
    (yf * w).sum().backward()
    (yr * w).sum().backward()
    torch.testing.assert_close(fast.table.grad, ref.table.grad, atol=1e-4, rtol=1e-4)
    scale = xr.grad.abs().max()
    torch.testing.assert_close(xf.grad / scale, xr.grad / scale, atol=1e-4, rtol=1e-3)


def test_table_gradient_accumulates_over_backward_calls():
    fast, ref = _pair()
    x = torch.rand(500, 3, generator=torch.Generator().manual_seed(3))
    for _ in range(2):
        fast(x).sum().backward()
        ref(x).sum().backward()
    torch.testing.assert_close(fast.table.grad, ref.table.grad, atol=1e-4, rtol=1e-4)


def test_a_point_on_a_dense_vertex_reads_that_entry():
    enc = HashEncoding(1, 2, 12, 4, 4)  # one dense level, scale 3, resolution 5
    enc.table.data.zero_()
    # x = 1/3 sits at grid position 1/3·3 + 0.5 = 1.5 → the cell between vertices 1 and 2, halfway.
    enc.table.data[0, 1 + 2 * 5 + 2 * 25] = torch.tensor([1.0, 2.0])
    enc.table.data[0, 2 + 2 * 5 + 2 * 25] = torch.tensor([3.0, 4.0])
    x = torch.tensor([[1 / 3, 1.5 / 3, 1.5 / 3]])
    torch.testing.assert_close(enc(x), torch.tensor([[2.0, 3.0]]), atol=1e-5, rtol=1e-5)


def test_fused_adam_matches_torch_adam():
    torch.manual_seed(0)
    big = torch.randn(70000, requires_grad=True)
    small = torch.randn(10, requires_grad=True)
    big2, small2 = big.detach().clone().requires_grad_(True), small.detach().clone().requires_grad_(True)
    ours = FusedAdam([big, small], lr=0.02, betas=(0.9, 0.99), eps=1e-15)
    theirs = torch.optim.Adam([big2, small2], lr=0.02, betas=(0.9, 0.99), eps=1e-15)
    for step in range(3):
        for p, q in ((big, big2), (small, small2)):
            (p.sin() * (step + 1)).sum().backward()
            (q.sin() * (step + 1)).sum().backward()
        ours.step()
        theirs.step()
        theirs.zero_grad()
        assert float(big.grad.abs().max()) == 0.0  # the fused step zeroes what it consumed
    torch.testing.assert_close(big, big2, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(small, small2, atol=1e-6, rtol=1e-5)


def _denormals(n: int) -> torch.Tensor:
    """n float32 denormals (5.9e-39), made from their bits: writing the number itself would flush it already."""
    return torch.full((n,), 0x00400000, dtype=torch.int32).view(torch.float32)


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="flush-to-zero is x86's MXCSR mode")
def test_denormals_flush_to_zero_on_every_worker_thread():
    n = 1 << 20  # large enough that torch and numba split it over their worker threads
    assert torch.count_nonzero(_denormals(n) * 3.0) == 0  # a normal 1.8e-38 wherever the mode is off
    param = torch.zeros(n, requires_grad=True)
    param.grad = _denormals(n)
    opt = FusedAdam([param])
    opt.step()  # the numba kernel: its first moment would be 0.1 · g, a denormal
    assert torch.count_nonzero(opt.state[param]["exp_avg"]) == 0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_path_stays_on_the_device_and_agrees():
    fast, _ = _pair()
    x = torch.rand(100, 3)
    cuda = HashEncoding(8, 2, 12, 4, 256).cuda()
    cuda.table.data.copy_(fast.table.data.cuda())
    y = cuda(x.cuda())
    assert y.device.type == "cuda"
    torch.testing.assert_close(y.cpu(), fast(x), atol=1e-5, rtol=1e-4)
