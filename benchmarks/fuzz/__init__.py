"""Adversarial fuzzing of vservo-gym's public inputs: one command reruns the bad-input review.

Run (from the repository root): ``PYTHONPATH=. .venv/bin/python -m benchmarks.fuzz [--seed 0] [--scale 1.0]
[--json results/fuzz.json] [--targets config,step,...,kill]``; ``python benchmarks/fuzz ...``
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
  (also: a plain JSON key of an agent file that makes ``load`` import a planted module -- "code ran" --, a zip bomb that
  inflates in memory, a ``pytorch_variables`` name that sets ``.data`` on a shared class, a known-truth estimate with
  status ok and a heading error over 3 deg, a config accepted at ``make`` that fails at ``reset`` on some seeds, a
  loader that accepts a NaN / negative / out-of-range state, a writer that changes a file's mode or the umask, a CLI
  command that fails only after its work; a resumed training run that is not bit-identical to the uninterrupted
  run of the same seed);
* **crash** -- the process died (the worker runs in a child process, so a segfault is counted) or hung past
  ``--timeout`` seconds; for ``kill``: ``--resume`` failed or the uninterrupted evaluation failed;
* **ok** -- a valid input accepted with sound output (or a byte flip in an unused part of an agent zip);
* **not landed** (``kill`` only) -- the process had ended before the signal: neither survived nor failed.

Targets: ``config`` (one env keyword / ParkingConfig, RobotLimits, CameraIntrinsics, RandomSceneSpec or Scene field set
to an adversarial value), ``step`` and ``vector`` (actions, seeds, reset options, step before reset; ``num_envs``,
``max_episode_steps``, ``autoreset_mode``), ``estimator`` (estimate_motion / estimate_motion_batch on random, extreme,
collapsed, duplicated, partly visible and malformed point sets with random EstimatorOptions), ``options``
(EstimatorOptions, AnalyticOptions, PlannerOptions fields), ``agent`` (damaged copies of ``ppo_motion.zip`` + ``.json``
given to :func:`vservo_gym.rl.zoo.load`: pickle payloads, plain keys naming a planted module, zip bombs,
``pytorch_variables`` names; "code ran" must be 0), ``frontend`` (``observation="frontend"`` with ``n_features`` and
palettes), ``spec`` (marginal RandomSceneSpec ranges reset on 50 seeds), ``vecnorm``, ``replay``, ``bc`` (saved
state with NaN / inf / negative / out-of-range fields), ``literal`` (``dict(...)`` config texts), ``atomic`` (modes,
umask, long names, trailing ``/``), ``cli`` (bad outputs and options of long commands) and ``kill`` (SIGKILLs of
``vservo-gym evaluate --json`` and of tiny PPO and SAC ``baselines.train`` runs, eval/save periods in both orders,
resumed until they finish and compared bit for bit with an uninterrupted run).  The inputs are a function of
``--seed`` (numpy Generator); kill moments depend on the machine's speed.  ``--scale`` multiplies the counts
(default: ~2000 config, ~250 step, ~250 vector, 20000 + 2000 estimator, 1200 options, ~80 agent, 10 + 4 x 3 kills;
the small fixed targets keep their size at scale >= 1).

The fuzzer runs against the ``vservo_gym`` that Python imports, also an older checkout (``PYTHONPATH=<copy of the
fuzzer>:<checkout>``, run from a folder without a ``benchmarks`` package): agent files, ``baselines`` and the env id
(``-v1``, or ``-v0`` before 0.6.0) come from that checkout.

Modules: ``harness`` (records, classification helpers, adversarial values, the child-process runner), ``env_targets``
(config, step, vector, options), ``estimator_target``, ``agent_target``, ``scene_targets`` (frontend, spec),
``state_targets`` (vecnorm, replay, bc, literal, atomic), ``cli_target``, ``kill_target`` and ``__main__`` (command
line, table, JSON report).  Imports point one way: ``__main__`` -> targets -> ``harness``.
"""
