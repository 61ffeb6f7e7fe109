"""The dataset card (README.md with YAML front matter, as the Hugging Face hub shows it)."""

from __future__ import annotations

import json
from pathlib import Path

from safegil_data.injectors import injector_class
from safegil_data.methods import method_info
from safegil_data.systems.task import TaskSystem


def write_card(root: Path, repo_id: str, system: TaskSystem, resolved, summary: dict, edit: dict | None = None
               ) -> Path:
    """``edit``: what `safegil edit` recorded (operation, sources); the hyperparameters shown are then those of the
    first source, and a section lists every source."""
    config = resolved.config
    t = summary["terminations"]
    info = method_info(config.method)
    injector = injector_class(config.method)
    uses_adversary = injector is not None and injector.uses_adversary
    methods = edit["methods"] if edit else [config.method]
    description = info.description if methods == [config.method] else \
        f"demonstrations collected with {', '.join(methods)}"
    tags = list(dict.fromkeys(["LeRobot", "safegil", "mpc-safegil", "imitation-learning", "safety", system.name,
                               *methods]))  # each once: the method may be mpc-safegil itself
    front = "\n".join([
        "---", "license: apache-2.0", "task_categories:", "- robotics", "tags:", *(f"- {t}" for t in tags),
        "configs:", "- config_name: default", "  data_files: data/*/*.parquet", "---"])
    scene = edit["card_config"].get("scene") if edit else config.scene  # an edit's card config has no files
    hyper = {
        "system": system.name, "method": "+".join(methods),
        "episodes": summary["episodes"] if edit else config.episodes, "seed": config.seed,
        "d_bar_max_fraction_of_u_bar": resolved.d_bar_max_fraction,
        "adversary_mppi": resolved.adversary.to_dict() if uses_adversary else None,
        **({"adversary_dynamics": config.adversary_dynamics} if uses_adversary else {}),
        "expert_mpc": resolved.expert.__dict__, "max_steps": resolved.max_steps, "dynamics": config.dynamics,
        "scene": "fixed: " + str(scene) if scene else "sampled per episode",
        **({"track": system.describe()["track"]} if system.track_bound else {}),
    }
    obs_names = ", ".join(system.observation_names[:3]) + ", ..."
    expert = resolved.expert.description
    how = info.how or ("the injector adds a disturbance; the system steps with "
                       "`applied_action = clip(action + disturbance)`")
    body = f"""
# {repo_id}

{description[0].upper() + description[1:]} for the `{system.name}` system, made with safegil (an
implementation of MPC-SafeGIL, Qiu, Ciftci and Bansal: *Safety-Aware Imitation Learning via MPC-Guided
Disturbance Injection*).

- **Task:** {resolved.task}.
- **Episodes:** {summary['episodes']} ({t['success']} success, {t['collision']} collision, {t['timeout']} timeout),
  **frames:** {summary['frames']:,} at {round(1 / system.dt)} fps.
- **How it was made:** at every step a privileged expert ({expert}, full state and scene) chooses
  `action`; {how}.
  The label is the expert's action, not the applied one, so the data teaches recoveries.

## Features

| key | meaning |
|---|---|
| `observation.state` | the policy's observation ({system.n_obs} values): {obs_names} |
| `observation.environment_state` | the full simulator state: {', '.join(system.state_names)} |
| `action` | the expert's label pi*(x_t): {', '.join(system.control_names)} |
| `disturbance` | the injected disturbance d_t |
| `applied_action` | clip(pi*(x_t) + d_t), what the system executed |
| `safety_margin` | l(x_t), signed distance to the failure set (m): nearest obstacle, or track edge; negative inside |
| `disturbance_bound` | d_bar used at the step (MPC-SafeGIL samples it from U(0, d_bar_max)) |

Per-episode metadata (seed, termination, obstacles, scene, minimum margin) are extra columns `safegil/*` of
`meta/episodes`; read them with `safegil_data.dataset.read_episode_metadata(root)`.

## Hyperparameters

```json
{json.dumps(hyper, indent=2)}
```

The full resolved configuration is `safegil/config.json`; a Rerun recording of every episode is
`safegil/recording.rrd` (`safegil view <dataset>`).

{_edit_section(edit) if edit else ""}## Loading

```python
from lerobot.datasets.lerobot_dataset import LeRobotDataset
ds = LeRobotDataset("{repo_id}", root="<this directory>")
```
"""
    path = root / "README.md"
    path.write_text(front + "\n" + body)
    return path


def _edit_section(edit: dict) -> str:
    rows = "\n".join(f"| {s['repo_id']} | {s['method']} | {s['seed']} | {_ranges(s['episodes'])} |"
                      for s in edit["sources"])
    merged = ("; each episode's `safegil/method`, `safegil/source_repo_id` and `safegil/source_episode` say where it "
              "came from") if edit["operation"] == "merge" else ""
    return f"""## Made with `safegil edit {edit['operation']}`

The hyperparameters above are those of the collection the first episode came from (through any earlier edits);
each source's own are in `safegil/config.json` (`edit`){merged}.

| source | method | seed | episodes |
|---|---|---|---|
{rows}

"""


def _ranges(indices: list[int]) -> str:
    """0,1,2,3,7 -> "0:4, 7" (half-open ranges, as `--episodes` takes them)."""
    parts, start = [], None
    for i, value in enumerate(indices):
        if start is None:
            start = value
        if i + 1 == len(indices) or indices[i + 1] != value + 1:
            parts.append(str(start) if value == start else f"{start}:{value + 1}")
            start = None
    return ", ".join(parts)
