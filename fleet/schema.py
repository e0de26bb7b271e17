"""JSON schema of experiment files (structure only; semantics are checked in :mod:`fleet.experiment`).

Units used in experiment files: seconds, hertz, and the *display unit* of every signal:
degrees for angles (and deg/s for angular rates), metres for lengths, the input's own unit
(V, us, ...) for inputs. Reference and initial values are deviations from each vehicle's trim.
"""

from __future__ import annotations

from .excitation import SEGMENTS as EXCITATION_SEGMENTS

NUMBER = {"type": "number"}
POSITIVE = {"type": "number", "exclusiveMinimum": 0}
NONNEG = {"type": "number", "minimum": 0}
NAME = {"type": "string", "pattern": "^[A-Za-z][A-Za-z0-9_-]*$"}
MATRIX = {"type": "array", "items": {"type": "array", "items": NUMBER, "minItems": 1}, "minItems": 1}
VECTOR = {"type": "array", "items": NUMBER, "minItems": 1}
WEIGHT = {"oneOf": [VECTOR, MATRIX, {"type": "object", "additionalProperties": {"oneOf": [VECTOR, MATRIX]}}]}

PARAMS = {"oneOf": [
    {"type": "string"},
    {"type": "object", "properties": {"set": {"type": "string"}}, "additionalProperties": NUMBER},
]}

PLANT_OPTIONS = {
    "model": {"enum": ["nonlinear", "linear"]},
    "saturation": {"type": "boolean"},
    "motor_lag": NONNEG,
    "friction": {
        "type": "object", "additionalProperties": False,
        "properties": {"static": NONNEG, "coulomb": NONNEG, "viscous": NONNEG},
    },
    "encoder_counts": {"type": "integer", "minimum": 1},
    "noise": {"type": "object", "additionalProperties": NONNEG},
    "delay": NONNEG,
    "input_resolution": NONNEG,
}

SCALAR_OR_WEIGHT = {"oneOf": [NUMBER, VECTOR, MATRIX]}
CONTROLLER = {
    "oneOf": [
        {"type": "object", "additionalProperties": False, "required": ["type"],
         "properties": {"type": {"const": "tracker"}}},
        {"type": "object", "additionalProperties": False, "required": ["type", "design", "poles"],
         "properties": {"type": {"const": "state_feedback"}, "design": {"const": "pole_placement"},
                        "poles": VECTOR, "throttle_states": {"type": "array", "items": {"type": "string"}},
                        "throttle_gains": VECTOR}},
        {"type": "object", "additionalProperties": False, "required": ["type", "design", "Q", "R"],
         "properties": {"type": {"const": "state_feedback"}, "design": {"const": "lq"},
                        "Q": SCALAR_OR_WEIGHT, "R": SCALAR_OR_WEIGHT, "discrete": {"type": "boolean"}}},
        {"type": "object", "additionalProperties": False, "required": ["type", "adaptive"],
         "properties": {"type": {"const": "dzul"}, "adaptive": {"type": "boolean"}, "theta0": NUMBER,
                        "delta": NONNEG, "gamma": NONNEG, "c1": NUMBER, "c2": NUMBER, "alpha1": NUMBER,
                        "alpha2": NUMBER, "k7": NUMBER, "k8": NUMBER}},
    ]
}

VEHICLE = {
    "type": "object",
    "additionalProperties": False,
    "required": ["id", "type"],
    "properties": {
        "id": NAME,
        "type": {"type": "string"},
        "params": PARAMS,
        "design_params": PARAMS,
        "initial": {"type": "object", "additionalProperties": NUMBER},
        "plant": {"type": "object", "additionalProperties": False, "properties": PLANT_OPTIONS},
        "controller": CONTROLLER,
    },
}

EDGE = {
    "type": "object",
    "additionalProperties": False,
    "required": ["follower", "source"],
    "properties": {
        "follower": NAME,
        "source": NAME,  # a vehicle id or "reference"
        "weight": NUMBER,
        "scale": {"oneOf": [NUMBER, VECTOR]},
    },
}

STRATEGY_NAMES = ["serial", "decentralized", "centralized"]
STRATEGY_OPTIONS = {
    "type": "object",
    "additionalProperties": False,
    "properties": {"Q": WEIGHT, "R": WEIGHT, "X0": {"oneOf": [{"enum": ["identity", "step"]}, MATRIX]},
                   "mask": {"enum": ["block_diagonal", "own_plus_predecessor_outputs"]}},
}

#: design.models: the model set of robust designs (fleet.robust_models)
MODELS = {
    "type": "object", "additionalProperties": False,
    "properties": {
        "objective": {"enum": ["average", "worst_case"]},
        "include_nominal": {"type": "boolean"},
        "sets": {"type": "array", "minItems": 1, "items": {"type": "object", "additionalProperties": {"oneOf": [
            {"type": "number"}, {"type": "string"}, {"type": "object", "additionalProperties": {"type": "number"}}]}}},
        "spread": {"type": "object", "additionalProperties": {"type": "number", "minimum": 0}},
        "samples": {"type": "integer", "minimum": 1},
        "seed": {"type": "integer", "minimum": 0},
    },
}

DESIGN = {
    "type": "object",
    "additionalProperties": False,
    "required": ["Q", "R"],
    "properties": {
        "strategies": {"oneOf": [
            {"type": "array", "items": {"enum": STRATEGY_NAMES}, "minItems": 1, "uniqueItems": True},
            {"type": "object", "propertyNames": {"enum": STRATEGY_NAMES}, "minProperties": 1,
             "additionalProperties": {"oneOf": [{"type": "null"}, STRATEGY_OPTIONS]}},
        ]},
        "Q": WEIGHT,
        "R": WEIGHT,
        "X0": {"oneOf": [{"enum": ["identity", "step"]}, MATRIX]},
        "sample_period": {"oneOf": [{"type": "null"}, POSITIVE]},
        "mask": {"enum": ["block_diagonal", "own_plus_predecessor_outputs"]},
        "models": MODELS,
    },
}

SEGMENT = {
    "oneOf": [
        {"type": "object", "additionalProperties": False, "required": ["step"], "properties": {"step": {
            "type": "object", "additionalProperties": False, "required": ["time", "magnitude"],
            "properties": {"time": NONNEG, "magnitude": NUMBER}}}},
        {"type": "object", "additionalProperties": False, "required": ["sine"], "properties": {"sine": {
            "type": "object", "additionalProperties": False, "required": ["amplitude", "frequency"],
            "properties": {"amplitude": NUMBER, "frequency": POSITIVE, "phase": NUMBER, "offset": NUMBER,
                           "start": NONNEG, "stop": NONNEG}}}},
        {"type": "object", "additionalProperties": False, "required": ["waypoints"], "properties": {"waypoints": {
            "type": "object", "additionalProperties": False,
            "properties": {
                "points": {"type": "array", "minItems": 1,
                           "items": {"type": "array", "items": NUMBER, "minItems": 2, "maxItems": 2}},
                "csv": {"type": "string"},
                "smoothing": NONNEG,
            },
            "oneOf": [{"required": ["points"]}, {"required": ["csv"]}]}}},
        *EXCITATION_SEGMENTS,  # prbs, multisine (fleet.excitation)
    ]
}

EXPERIMENT = {
    "type": "object",
    "additionalProperties": False,
    "required": ["name", "fleet", "reference", "run"],
    "properties": {
        "name": NAME,
        "description": {"type": "string"},
        "fleet": {"type": "array", "items": VEHICLE, "minItems": 1},
        "topology": {"oneOf": [
            {"enum": ["serial", "leader_follower"]},
            {"type": "object", "additionalProperties": False, "required": ["edges"],
             "properties": {"edges": {"type": "array", "items": EDGE, "minItems": 1}}},
        ]},
        "design": DESIGN,
        "reference": {"type": "object", "minProperties": 1,
                      "additionalProperties": {"type": "array", "items": SEGMENT}},
        "plant": {"type": "object", "additionalProperties": False,
                  "properties": {**PLANT_OPTIONS, "seed": {"type": "integer", "minimum": 0}}},
        "run": {
            "type": "object",
            "additionalProperties": False,
            "required": ["duration"],
            "properties": {
                "duration": POSITIVE,
                "control_rate": POSITIVE,
                "integration_step": POSITIVE,
                "divergence_limit": POSITIVE,
            },
        },
        "backend": {"oneOf": [
            {"enum": ["sim", "bus"]},
            {"type": "object", "additionalProperties": False, "required": ["type"],
             "properties": {"type": {"enum": ["sim", "bus"]}, "mode": {"enum": ["lockstep", "realtime"]},
                            "remote_rigs": {"type": "array", "items": NAME, "uniqueItems": True},
                            "remote_agents": {"type": "array", "items": NAME, "uniqueItems": True},
                            "rig_timeout": POSITIVE,
                            "security": {"type": "string"},
                            "safety": {"type": "object"},
                            "host_tuning": {"type": "boolean"},
                            "lowlatency": {"type": "boolean"},
                            "connect": {"type": "array", "items": {"type": "string"}}}},
        ]},
        "provenance": {"type": "object"},
        "outputs": {
            "type": "object",
            "additionalProperties": False,
            "properties": {"figures": {"type": "boolean"}, "log_every": {"type": "integer", "minimum": 1}},
        },
    },
}
