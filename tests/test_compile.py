"""The compiled tick (fused ray casting) gives the eager tick's results."""

import pytest
import torch

from qnav.sim import World, make_scenario


@pytest.mark.slow
@pytest.mark.parametrize("name", ["dynamic", "waterworld"])
def test_compiled_world_matches_eager(name):
    eager = World(make_scenario(name), 16, seed=0)
    fused = World(make_scenario(name), 16, seed=0, compile=True)
    gen = torch.Generator().manual_seed(0)
    for _ in range(30):
        action = torch.randint(0, 4, (16,), generator=gen)
        a, b = eager.step(action), fused.step(action)
        assert torch.allclose(a.obs, b.obs, atol=1e-4)
        assert torch.equal(a.caught, b.caught) and torch.equal(a.contacts, b.contacts)
        assert torch.allclose(eager.obj_pos, fused.obj_pos, atol=1e-3)
        done = a.terminated | a.truncated
        eager.reset(done)
        fused.reset(done)
