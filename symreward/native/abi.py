"""The C interface of the kernels (``common.h``), mirrored once for ctypes: the named sizes and
row layouts, a Structure per C struct (same field names, in order) and the prototype of every
exported function. ``tests/test_native_abi.py`` checks all of it against the compiled library
(``symreward_abi_fields`` and ``symreward_abi_constants`` in ``abi.c``: offsetof, sizeof and the
type of every field, the value of every constant) and against the prototypes in ``common.h``.
"""

from __future__ import annotations

import ctypes
from ctypes import c_double, c_float, c_int, c_int32, c_int64, c_void_p

# --- sizes and layouts ---------------------------------------------------------------------------
OBS_DIM = 4  # a CartPole observation (and state)
# columns of the (B, CP_PARAMS) float64 physics parameters
(CP_FORCE_MAG, CP_POLEMASS_LENGTH, CP_TOTAL_MASS, CP_GRAVITY, CP_LENGTH, CP_MASSPOLE, CP_TAU,
 CP_PARAMS) = range(8)
# columns of a PPO minibatch row: observation, action, old log probability, advantage, return,
# old value
PPO_OBS, PPO_ACTION, PPO_LOGPROB, PPO_ADVANTAGE, PPO_RETURN, PPO_VALUE, PPO_ROW = (
    0, OBS_DIM, OBS_DIM + 1, OBS_DIM + 2, OBS_DIM + 3, OBS_DIM + 4, OBS_DIM + 5)
# columns of a DQN replay row: observation, next observation, action, reward, terminated
DQN_OBS, DQN_NEXT_OBS, DQN_ACTION, DQN_REWARD, DQN_TERMINATED, DQN_ROW = (
    0, OBS_DIM, 2 * OBS_DIM, 2 * OBS_DIM + 1, 2 * OBS_DIM + 2, 2 * OBS_DIM + 3)
ACT_TANH, ACT_RELU = 0, 1
# CartPole's standard sizes; every (I, STD_H1, STD_H2, O) with I in STD_INPUTS and O in
# STD_OUTPUTS has its own copy of each loop nest, and only those take the AMX path
STD_I, STD_H1, STD_H2, STD_O, STD_O_MAX = OBS_DIM, 64, 64, 2, 3
STANDARD_SIZES = (STD_I, STD_H1, STD_H2, STD_O)
STD_INPUTS, STD_OUTPUTS = (2, 4, 6), (2, 3)
# the envs a rollout steps (rollout_t.env_kind)
ENV_CARTPOLE, ENV_MOUNTAINCAR, ENV_ACROBOT = 0, 1, 2


def is_standard(sizes: tuple[int, ...]) -> bool:
    """True for the (I, H1, H2, O) sizes the kernels specialise (and the AMX path takes)."""
    return (len(sizes) == 4 and sizes[0] in STD_INPUTS and sizes[1] == STD_H1
            and sizes[2] == STD_H2 and sizes[3] in STD_OUTPUTS)


def ppo_row(inputs: int) -> int:
    """Floats per PPO minibatch row of a net with ``inputs`` inputs (PPO_ROW_FLOATS)."""
    return inputs + PPO_ROW - OBS_DIM


def dqn_row(inputs: int) -> int:
    """Floats per DQN replay row of a net with ``inputs`` inputs (DQN_ROW_FLOATS)."""
    return 2 * inputs + DQN_ROW - 2 * OBS_DIM
AMX_ROWS = 32  # the AMX steps take minibatches of a multiple of this many rows
# bits of kernels_build_features(): how kernels.c was compiled
BUILD_AVX512F, BUILD_AVX512BF16, BUILD_AMX, BUILD_ASAN = 1, 2, 4, 8

CONSTANT_NAMES = (
    "OBS_DIM", "CP_FORCE_MAG", "CP_POLEMASS_LENGTH", "CP_TOTAL_MASS", "CP_GRAVITY", "CP_LENGTH",
    "CP_MASSPOLE", "CP_TAU", "CP_PARAMS", "PPO_OBS", "PPO_ACTION", "PPO_LOGPROB", "PPO_ADVANTAGE",
    "PPO_RETURN", "PPO_VALUE", "PPO_ROW", "DQN_OBS", "DQN_NEXT_OBS", "DQN_ACTION", "DQN_REWARD",
    "DQN_TERMINATED", "DQN_ROW", "ACT_TANH", "ACT_RELU", "STD_I", "STD_H1", "STD_H2", "STD_O",
    "STD_O_MAX", "ENV_CARTPOLE", "ENV_MOUNTAINCAR", "ENV_ACROBOT",
    "AMX_ROWS", "BUILD_AVX512F", "BUILD_AVX512BF16", "BUILD_AMX", "BUILD_ASAN")

# --- structs -------------------------------------------------------------------------------------
_i32, _i64, _f32, _f64, _ptr = c_int32, c_int64, c_float, c_double, c_void_p


class _Struct(ctypes.Structure):
    """A struct of common.h; ``c_name`` is its C name."""

    c_name = ""


class MLP(_Struct):
    c_name = "mlp_t"
    _fields_ = [("I", _i64), ("H1", _i64), ("H2", _i64), ("O", _i64),
                ("W1", _ptr), ("b1", _ptr), ("W2", _ptr), ("b2", _ptr), ("W3", _ptr), ("b3", _ptr)]


class Nets(_Struct):
    c_name = "nets_t"
    _fields_ = [("net", _ptr), ("nets", _i64), ("net0", _i64), ("net_step", _i64),
                ("nets_per_in", _i64), ("M", _i64), ("x", _ptr), ("x_block_stride", _i64),
                ("x_row_stride", _i64), ("act", _i32), ("scratch", _ptr)]


class Loss(_Struct):
    c_name = "loss_t"
    _fields_ = [("net", _ptr), ("grad", _ptr), ("a0", _i64), ("K", _i64), ("M", _i64),
                ("rows", _ptr), ("agent_stride", _i64), ("h2", _ptr), ("out", _ptr),
                ("dz2", _ptr), ("dz2_bf16", _i32), ("act", _i32), ("stats", _ptr),
                ("scratch", _ptr)]


class Trainer(_Struct):
    c_name = "trainer_t"
    _fields_ = [("P", _ptr), ("G", _ptr), ("M1", _ptr), ("M2", _ptr), ("W2b", _ptr),
                ("W2tb", _ptr), ("W2t", _ptr), ("W2v", _ptr), ("W2tv", _ptr)]


class AMXBatch(_Struct):
    c_name = "amx_batch_t"
    _fields_ = [("a0", _i64), ("K", _i64), ("M", _i64), ("rows", _ptr), ("agent_stride", _i64),
                ("ws", _ptr), ("stats", _ptr), ("norms", _ptr)]


class PPOCoef(_Struct):
    c_name = "ppo_coef_t"
    _fields_ = [("clip_coef", _f32), ("ent_coef", _f32), ("vf_coef", _f32),
                ("norm_adv", _i32), ("clip_vloss", _i32)]


class Adam(_Struct):
    c_name = "adam_t"
    _fields_ = [("max_norm", _f32), ("lr", _f32), ("beta1", _f32), ("beta2", _f32), ("eps", _f32),
                ("decay", _f32), ("step", _i64)]


class EnvConsts(_Struct):
    c_name = "env_consts_t"
    _fields_ = [("reset_low", _f64), ("reset_high", _f64), ("x_threshold", _f64),
                ("theta_threshold", _f64), ("max_steps", _i64)]


class CartPoleStep(_Struct):
    c_name = "cartpole_step_t"
    _fields_ = [("B", _i64), ("state", _ptr), ("elapsed", _ptr), ("push_right", _ptr),
                ("params", _ptr), ("noise", _ptr), ("new_state", _ptr), ("new_elapsed", _ptr),
                ("obs", _ptr), ("final_obs", _ptr), ("terminated", _ptr), ("truncated", _ptr),
                ("episode_length", _ptr)]


class Rollout(_Struct):
    c_name = "rollout_t"
    _fields_ = [("net", _ptr), ("kind", _i32), ("act", _i32), ("W2b", _ptr), ("round_z2", _i32),
                ("agents", _i64), ("envs", _i64), ("steps", _i64), ("obs", _ptr), ("state", _ptr),
                ("elapsed", _ptr), ("params", _ptr), ("consts", _ptr), ("u", _ptr),
                ("rand_a", _ptr), ("eps", _ptr), ("noise", _ptr), ("xs", _ptr), ("logits", _ptr),
                ("actions", _ptr), ("final_obs", _ptr), ("terminated", _ptr),
                ("truncated", _ptr), ("lengths", _ptr), ("qvalues", _ptr), ("scratch", _ptr),
                ("rewards", _ptr), ("env_kind", _i32)]


class ABIField(_Struct):
    c_name = "abi_field_t"
    _fields_ = [("record", ctypes.c_char_p), ("field", ctypes.c_char_p), ("kind", ctypes.c_char_p),
                ("offset", _i64), ("size", _i64)]


class ABIConstant(_Struct):
    c_name = "abi_constant_t"
    _fields_ = [("name", ctypes.c_char_p), ("value", _i64)]


STRUCTS = (MLP, Nets, Loss, Trainer, AMXBatch, PPOCoef, Adam, EnvConsts, CartPoleStep, Rollout,
           ABIField, ABIConstant)

# --- functions: argtypes and restype of each prototype in common.h -------------------------------
_P = _ptr
SIGNATURES: dict[str, tuple[tuple[type, ...], type | None]] = {
    "hidden1_fwd": ((_P, _P, _P), None),
    "head_fwd": ((_P, _P, c_int, _P, _P), None),
    "mlp_fwd": ((_P, _P, c_int, _P), None),
    "hidden1_bwd": ((_P, _P, _P, _P, c_int), None),
    "ppo_loss_bwd": ((_P, _P), None),
    "dqn_loss_bwd": ((_P, _P, _f32, _f32), None),
    "clip_adam": ((_P, _P, _i64, _i64, _i64, _P, c_int, _P), None),
    "refresh_shadows": ((_P, _i64, _i64), None),
    "kernel_scratch_floats": ((_P, _i64), _i64),
    "kernels_build_features": ((), c_int),
    "amx_enable": ((), c_int),
    "amx_workspace_floats": ((_i64,), _i64),
    "ppo_agents_step_amx": ((_P, _P, _P, _P), c_int),
    "ppo_update_amx": ((_P, _P, _i64, _P, _P), c_int),
    "dqn_agents_step_amx": ((_P, _P, _P, _f32, _f32, _P), c_int),
    "ppo_agents_step_f32": ((_P, _P, _P, _P), c_int),
    "ppo_update_f32": ((_P, _P, _i64, _P, _P), c_int),
    "dqn_agents_step_f32": ((_P, _P, _P, _f32, _f32, _P), c_int),
    "f32_steps_fma": ((), c_int),
    "cartpole_step": ((_P, _P), None),
    "rollout": ((_P,), None),
    "hash32_fill": ((_P, _i64, _i64, _i64, _P), None),
    "permutations": ((_P, _i64, _i64, _P), None),
    "symreward_abi_fields": ((_P,), ctypes.POINTER(ABIField)),
    "symreward_abi_constants": ((_P,), ctypes.POINTER(ABIConstant)),
}


# --- classic.c (MountainCar-v0, Acrobot-v1): sizes, row layouts, struct, functions ------------
MC_STATE_DIM, MC_OBS_DIM, MC_NOISE_DIM, AC_STATE_DIM, AC_OBS_DIM, AC_NOISE_DIM = 2, 2, 1, 4, 6, 4
(MC_FORCE, MC_GRAVITY, MC_MAX_SPEED, MC_MIN_POSITION, MC_MAX_POSITION, MC_GOAL_POSITION,
 MC_GOAL_VELOCITY, MC_PARAMS) = range(8)
(AC_DT, AC_D1_CONST, AC_D1_SQ, AC_D1_COS, AC_M2, AC_I1, AC_I2, AC_D2_SQ, AC_D2_COS, AC_PHI2,
 AC_PHI1_SQ, AC_PHI1_CROSS, AC_PHI1_COS, AC_DD2_SQ, AC_DD2_DEN, AC_MAX_VEL_1, AC_MAX_VEL_2,
 AC_PARAMS) = range(18)
CONSTANT_NAMES += (
    "MC_STATE_DIM", "MC_OBS_DIM", "MC_NOISE_DIM", "AC_STATE_DIM", "AC_OBS_DIM", "AC_NOISE_DIM",
    "MC_FORCE", "MC_GRAVITY", "MC_MAX_SPEED", "MC_MIN_POSITION", "MC_MAX_POSITION",
    "MC_GOAL_POSITION", "MC_GOAL_VELOCITY", "MC_PARAMS", "AC_DT", "AC_D1_CONST", "AC_D1_SQ",
    "AC_D1_COS", "AC_M2", "AC_I1", "AC_I2", "AC_D2_SQ", "AC_D2_COS", "AC_PHI2", "AC_PHI1_SQ",
    "AC_PHI1_CROSS", "AC_PHI1_COS", "AC_DD2_SQ", "AC_DD2_DEN", "AC_MAX_VEL_1", "AC_MAX_VEL_2",
    "AC_PARAMS")


class ClassicStep(_Struct):
    c_name = "classic_step_t"
    _fields_ = [("B", _i64), ("state", _ptr), ("elapsed", _ptr), ("actions", _ptr),
                ("params", _ptr), ("noise", _ptr), ("new_state", _ptr), ("new_elapsed", _ptr),
                ("obs", _ptr), ("final_obs", _ptr), ("reward", _ptr), ("terminated", _ptr),
                ("truncated", _ptr), ("episode_length", _ptr), ("reset_low", _f64),
                ("reset_high", _f64), ("max_steps", _i64)]


STRUCTS += (ClassicStep,)
SIGNATURES["mountaincar_step"] = ((_P,), _i64)
SIGNATURES["acrobot_step"] = ((_P,), _i64)


def bind(lib: ctypes.CDLL) -> None:
    """Give every exported function of ``lib`` its argtypes and restype."""
    for name, (args, restype) in SIGNATURES.items():
        fn = getattr(lib, name)
        fn.argtypes = list(args)
        fn.restype = restype


def c_fields(lib: ctypes.CDLL) -> list[tuple[str, str, str, int, int]]:
    """(struct, field, kind, offset, size) of every struct field as the compiled library has it;
    field "" is the whole struct (kind "struct", its sizeof)."""
    count = c_int64()
    rows = lib.symreward_abi_fields(ctypes.byref(count))
    return [(r.record.decode(), r.field.decode(), r.kind.decode(), r.offset, r.size)
            for r in rows[:count.value]]


def c_constants(lib: ctypes.CDLL) -> dict[str, int]:
    """The named sizes and layouts as the compiled library has them."""
    count = c_int64()
    rows = lib.symreward_abi_constants(ctypes.byref(count))
    return {r.name.decode(): r.value for r in rows[:count.value]}
