"""Pictures people would rather look at than read: learning curves, the paper's Fig. 5 (clearance over time),
an episode's trajectory and GIF, an Optuna study's history; `qnav.eval.compare` draws its bar charts with these
helpers."""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.patches import Circle


def subplots(*grid: int, figsize: tuple[float, float], **kwargs):
    """A figure and its axes without pyplot: no global state, no backend switched (notebooks keep theirs)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*grid, **kwargs)


def save_figure(fig: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Lay `fig` out and write it to `path` (the format from its suffix); returns the path."""
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    return path


def learning_curves(history: list[dict], path: str | Path, title: str = "") -> Path:
    """Reward per step, targets and contacts per 1k, epsilon and loss over frames, as one PNG."""
    frames = [row["frames"] for row in history]
    fig, axes = subplots(2, 2, figsize=(11, 7), sharex=True)
    panels = [
        (axes[0, 0], ["reward_per_step"], "reward per step"),
        (axes[0, 1], ["targets_per_1k", "contacts_per_1k"], "per 1000 steps"),
        (axes[1, 0], ["epsilon"], "epsilon"),
        (axes[1, 1], ["loss"], "loss"),
    ]
    for ax, keys, label in panels:
        for key in keys:
            points = [(f, row[key]) for f, row in zip(frames, history, strict=True) if key in row]
            if points:
                ax.plot(*zip(*points, strict=True), label=key, linewidth=1)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if len(keys) > 1:
            ax.legend()
    for ax in axes[1]:
        ax.set_xlabel("frames")
    fig.suptitle(title)
    return save_figure(fig, path)


def clearance_over_time(recording, safety_distance: float, path: str | Path, title: str = "") -> Path:
    """The paper's Fig. 5: clearance to the nearest obstacle over one episode, the safety distance as a line,
    contacts (red x) and catches (blue o) marked."""
    steps = recording.steps
    fig, ax = subplots(figsize=(9, 3.6))
    finite = steps["clearance"].replace([float("inf")], float("nan"))
    ax.plot(steps["step"], finite, color="k", linewidth=1, label="clearance to nearest obstacle")
    ax.axhline(safety_distance, color="tab:orange", linestyle="--", label=f"safety distance ({safety_distance:g})")
    ax.axhline(0, color="grey", linewidth=0.5)
    hits = steps[steps["contacts"] > 0]
    ax.scatter(hits["step"], hits["clearance"], color="tab:red", marker="x", zorder=3, label="contact")
    caught = steps[steps["caught"] > 0]
    ax.scatter(
        caught["step"], finite[caught.index], color="tab:blue", marker="o", s=18, zorder=3, label="target caught"
    )
    ax.set_xlabel("step")
    ax.set_ylabel("clearance (px)")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def trajectory(recording, width: float, height: float, radius: float, path: str | Path, title: str = "") -> Path:
    """Top-down plot of one episode: walls, the objects where they started, the robot's path."""
    fig, ax = subplots(figsize=(8, 8 * height / width))
    for x1, y1, x2, y2 in recording.walls:
        ax.plot([x1, x2], [y1, y2], color="k", linewidth=2)
    if recording.objects:
        first = recording.objects[0]
        for x, y, is_target, alive in first:
            if alive:
                ax.add_patch(Circle((x, y), radius, color="tab:blue" if is_target else "tab:red", alpha=0.6))
    steps = recording.steps
    ax.plot(steps["robot_x"], steps["robot_y"], color="tab:green", linewidth=1.2, label="robot path")
    if len(steps):
        ax.scatter(steps["robot_x"].iloc[:1], steps["robot_y"].iloc[:1], color="tab:green", marker="s", label="start")
    if recording.goal is not None:
        ax.scatter(*recording.goal, color="orange", marker="*", s=250, edgecolors="k", zorder=4, label="goal")
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)  # y down, as on screen
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8)
    return save_figure(fig, path, dpi=100)


def animation(frames, path: str | Path, fps: int = 20) -> Path:
    """An animated GIF of rendered frames (RGB uint8 arrays). The simulator's frames hold few colours, so each is
    written with its exact palette (a tenth of the time of PIL's quantiser); a frame of more than 256 colours is
    quantised."""
    import numpy as np
    from PIL import Image

    images = []
    for frame in frames:
        rgb = np.ascontiguousarray(frame[..., :3], dtype=np.uint8)
        codes = (rgb[..., 0].astype(np.uint32) << 16) | (rgb[..., 1].astype(np.uint32) << 8) | rgb[..., 2]
        colours, indices = np.unique(codes, return_inverse=True)
        if len(colours) > 256:
            images.append(Image.fromarray(rgb).quantize())
            continue
        image = Image.fromarray(indices.reshape(codes.shape).astype(np.uint8), mode="P")
        palette = np.stack([colours >> 16, (colours >> 8) & 255, colours & 255], axis=1).astype(np.uint8)
        image.putpalette(palette.tobytes())
        images.append(image)
    path = Path(path)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path


def episode_pictures(recording, scenario, title: str, folder: str | Path, suffix: str = "") -> list[Path]:
    """Fig. 5, the trajectory and (when frames were kept) the GIF of a recorded episode, into `folder`."""
    folder = Path(folder)
    if recording is None or not len(recording.steps):
        return []
    paths = [
        clearance_over_time(recording, scenario.safety_distance, folder / f"fig5_clearance{suffix}.png", title),
        trajectory(
            recording,
            scenario.width,
            scenario.height,
            scenario.object_radius,
            folder / f"trajectory{suffix}.png",
            title,
        ),
    ]
    if recording.frames:
        paths.append(animation(recording.frames, folder / f"episode{suffix}.gif"))
    return paths
