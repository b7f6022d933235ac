"""A short sweep config for the multi-process tests (test_cluster, test_distributed): the
paper's adaptive circle run over 2 s, 8 samples of ±20 % plants in chunks of 2."""

from pathlib import Path

from hyriso_jax.builtin_robots import configs_dir

RUN = f'''base = "{configs_dir() / "paper" / "circle_adaptive.toml"}"
name = "cluster_probe"
horizon = 2.0
[solver]
n_save = 21
'''
SWEEP = '''name = "cluster_probe"
run = "run.toml"
samples = {samples}
chunk = 2
seed = 3
{extra}
[controllers.adaptive]
kind = "adaptive"
lam = 18.0
ks = 1.0
gamma = 2.75
theta0 = 0.05

[uncertainty]
default = {{ dist = "uniform_rel", rel = 0.2 }}
'''


def write_sweep(folder: Path, samples: int = 8, extra: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "run.toml").write_text(RUN)
    (folder / "sweep.toml").write_text(SWEEP.format(samples=samples, extra=extra))
    return folder / "sweep.toml"
