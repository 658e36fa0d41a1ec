"""Moved to :mod:`vservo_gym.rl.safe_io` (the installed package); re-exported here for old imports."""
from vservo_gym.rl.safe_io import (  # noqa: F401
    CHECKSUMS,
    MIRROR_POLICY_MODULES,
    UnsafeFileError,
    jsonable_policy_kwargs,
    load_model,
    load_replay_buffer,
    parse_literal,
    policy_kwargs_from_json,
    read_checksums,
    read_zip_data,
    save_replay_buffer,
    saved_shape,
    sha256,
    vecnormalize_from_state,
    vecnormalize_state,
    verify_checksum,
    write_checksums,
)
from vservo_gym.rl.safe_io import __all__  # noqa: F401
