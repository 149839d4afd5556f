"""`qnav demo`: a few worlds under a random policy or a brain, in any layout; a top-down picture and a GIF of the
first, with its rays up to what each senses and its path since its episode began."""

from __future__ import annotations

import torch
from PIL import Image
from tqdm import tqdm

from qnav.agents.brain import BrainError, load_brain
from qnav.cli.app import fail, hydra_app, run_dir
from qnav.cli.schema import DemoConfig
from qnav.envs.render import render_world
from qnav.eval.plots import animation
from qnav.sim import World


@hydra_app("demo")
def main(cfg: DemoConfig) -> None:
    brain = None
    if cfg.brain:
        try:
            brain = load_brain(cfg.brain, cfg.device)
            brain.check_compatible(cfg.scenario)
        except (FileNotFoundError, BrainError) as error:
            fail(str(error))
    world = World(cfg.scenario, cfg.num_worlds, device=cfg.device, seed=cfg.seed)
    generator = torch.Generator(device=world.device).manual_seed(cfg.seed + 1)
    path = [world.robot_pos[0].tolist()]  # world 0's positions since its episode began
    frames, caught, contacts = [render_world(world, path=path)], 0, 0
    for step in tqdm(range(cfg.steps), desc="demo", unit="step"):
        if brain is not None:
            action = brain.act(world.obs)
        else:
            action = torch.randint(0, 4, (cfg.num_worlds,), generator=generator, device=world.device)
        out = world.step(action)
        caught += int(out.caught.sum())
        contacts += int(out.contacts.sum())
        done = out.terminated | out.truncated
        if bool(done.any()):
            world.reset(done)
        if bool(done[0]):
            path = []
        path.append(world.robot_pos[0].tolist())
        if (step + 1) % cfg.gif_every == 0:
            frames.append(render_world(world, path=path))
    out_dir = run_dir()
    Image.fromarray(frames[-1]).save(out_dir / "demo.png")
    animation(frames, out_dir / "demo.gif", fps=25)
    steps = cfg.steps * cfg.num_worlds
    who = f"brain {cfg.brain}" if brain is not None else "random policy"
    print(f"{steps} env-steps: {caught} targets caught, {contacts} obstacle contacts ({who})")
    print(f"wrote {out_dir / 'demo.png'} and {out_dir / 'demo.gif'}")
