"""Adversarial fuzzing of vservo-gym's public inputs: one command reruns the bad-input review.

Run (from the repository root): ``PYTHONPATH=. .venv/bin/python -m benchmarks.fuzz [--seed 0] [--scale 1.0]
[--json results/fuzz.json] [--targets config,step,vector,estimator,options,agent,kill]``; ``python benchmarks/fuzz ...``
(the package directory as a script) does the same.  Prints a Markdown table of counts per target and up to ``--examples``
(10) inputs per target that were unclear, silently bad or crashed (value, exception type and message);
``--json`` also writes every such input (atomically, :func:`vservo_gym.tools.atomic.write_text`).

Every input tried lands in exactly one category:

* **clear error** -- rejected with ``TypeError``/``ValueError``/``gymnasium.error.Error`` (agent files: ``ValueError``/
  ``FileNotFoundError``) whose message names what is wrong (the field, ``action``/``seed``/``options``/``reset``, the
  estimator argument, the agent's file);
* **unclear error** -- rejected with any other exception, with a message that does not name it, or a *valid* input
  rejected;
* **silent bad** -- accepted although invalid (a bool field given ``'no'``, an int field given ``1.5``, a nan or
  inf -- except the documented ``a_v_max``/``a_w_max`` = inf --, a str, container or object for a number; an action
  of the wrong shape, a bad seed or reset option), or accepted and then wrong: a non-finite or out-of-space
  observation, reward or ``info`` entry, an exception later (reset, 20 random steps, a policy run with the options),
  a non-reproducible seed, an env broken after a rejected input, an estimate with status ok/two_point and a
  non-finite output or of a collapsed image, single and batch estimates that differ, a damaged agent file that
  loads and acts differently, or damaged artefacts after a SIGKILL;
* **crash** -- the process died (the worker runs in a child process, so a segfault is counted) or hung past
  ``--timeout`` seconds; for ``kill``: ``--resume`` failed or the uninterrupted evaluation failed;
* **ok** -- a valid input accepted with sound output (or a byte flip in an unused part of an agent zip).

Targets: ``config`` (one env keyword / ParkingConfig, RobotLimits, CameraIntrinsics, RandomSceneSpec or Scene field set
to an adversarial value), ``step`` and ``vector`` (actions, seeds, reset options, step before reset; ``num_envs``,
``max_episode_steps``, ``autoreset_mode``), ``estimator`` (estimate_motion / estimate_motion_batch on random, extreme,
collapsed, duplicated, partly visible and malformed point sets with random EstimatorOptions), ``options``
(EstimatorOptions, AnalyticOptions, PlannerOptions fields), ``agent`` (damaged copies of vservo_gym/rl/agents/ppo.zip +
ppo.json given to :func:`vservo_gym.rl.zoo.load`; "code ran" counts pickle payloads that executed and must be 0) and ``kill``
(SIGKILLs of ``vservo-gym evaluate --json`` and of a tiny ``baselines.train`` run resumed until it finishes).  The inputs
are a function of ``--seed`` (numpy Generator); kill moments depend on the machine's speed.  ``--scale`` multiplies the
counts (default: ~2000 config, ~250 step, ~250 vector, 20000 estimator, 1200 options, ~50 agent, 10 + 4 kills).

Modules: ``harness`` (records, classification helpers, adversarial values, the child-process runner), ``env_targets``
(config, step, vector, options), ``estimator_target``, ``agent_target``, ``kill_target`` and ``__main__`` (command line,
table, JSON report).  Imports point one way: ``__main__`` -> targets -> ``harness``.
"""
