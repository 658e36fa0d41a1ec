"""Validation during training is the evaluation of the reported numbers (issue 18, defect 3):
``baselines/train.py`` selected checkpoints with SB3's ``evaluate_policy`` (other episodes, the
SB3 wrapper's inputs), while the numbers reported come from ``vservo_gym.tools.evaluation``."""
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402

from baselines import train  # noqa: E402
from baselines.common import EVAL_SEED  # noqa: E402
from vservo_gym.rl.zoo import load  # noqa: E402
from vservo_gym.tools.evaluation import evaluate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
AGENT = ROOT / "baselines" / "candidates" / "ppo_park.zip"  # a trained agent: its episodes end at different steps


@pytest.mark.slow
def test_validation_numbers_are_the_evaluation_of_the_saved_model(tmp_path):
    torch.set_num_threads(1)
    env_id, block = train.load_config(str(ROOT / "baselines" / "configs" / "ppo_park_ft.yml"), None)
    kw = {**block["env_kwargs"], "success_rule": "reached", "max_episode_steps": 150}
    block.update(n_envs=2, eval_n_envs=2, env_kwargs=kw, init_from=str(AGENT))
    train_env, eval_env = train.make_envs(env_id, block, seed=0)
    model = train.build_model("ppo", block, train_env, 0, None)
    train._init_from(model, str(AGENT), block)  # its weights and VecNormalize statistics
    returns, lengths, successes = train._evaluator(eval_env, 5)(model)
    train._save_model("ppo", env_id, block)(model, tmp_path / "m.zip")
    res = evaluate(load("m", tmp_path / "m.zip"), kw, episodes=5, seed=EVAL_SEED, num_envs=2, progress=False)
    assert lengths == [r.steps for r in res.records] and successes == [r.success for r in res.records]
    assert len(set(lengths)) > 1 and len(returns) == 5, lengths  # episodes that end at different steps: a test that can fail
