"""The start-up handshake of a stack: the plant node's ``lockstep.*`` parameters (what it
waits for) and every node's handshake parameters, computed from the built stack.
"""

from __future__ import annotations

from gpc_ros.scenario.params_files import coerce_value
from gpc_ros.scenario.stack import Stack, supervisor_model_topic


def lockstep_parameters(
    stack: Stack, *, observers: int = 0, recorder: bool = False
) -> dict[str, object]:
    """The plant node's ``lockstep.*`` parameters for this stack: what it waits for.

    ``observers`` counts extra subscribers of ``y``, ``u``, ``u_applied`` and ``model`` (test
    observers); ``recorder`` adds the recorder (to every topic) and its credit topic.
    """
    extra = 1 if recorder else 0
    adaptive = stack.estimator is not None
    sup = stack.supervisor is not None
    subscribers = {
        'y': 1 + adaptive + sup,
        'u_applied': 1 + adaptive,
        '/clock': 1,
        'u': 1 + sup,
        'controller/done': 1 + sup,
        'setpoint': 1 + adaptive + sup,
    }
    model_topic = supervisor_model_topic(stack.settings) if sup else ''
    if adaptive:
        subscribers['model'] = 1 + (model_topic == 'model')
    if stack.settings.model_from_plant:
        subscribers['plant/true_model'] = 1 + (model_topic == 'plant/true_model')
    acks = ['scenario/done']
    if adaptive:
        acks.append('estimator/done')
    if sup:
        acks.append('supervisor/done')
    observed = {'y', 'u', 'u_applied', 'model'}
    entries = [
        f'{topic}:{count + extra + (observers if topic in observed else 0)}'
        for topic, count in subscribers.items()
    ]
    entries += [f'{topic}:1' for topic in acks]
    return {
        'lockstep.max_samples': stack.schedule.n_samples,
        'lockstep.input_topics': ['u'],
        'lockstep.input_stamps': ['u:controller/done'],
        'lockstep.ack_topics': acks,
        'lockstep.wait_for_subscribers': entries,
        'lockstep.credit_topic': 'recorder/written' if recorder else '',
    }


def coerce_param_value(current: object, value: object) -> object:
    """A YAML value for a parameter whose current value is ``current`` (its type): an int for
    a double becomes a float, anything for a string parameter becomes its text."""
    if isinstance(current, float):
        return coerce_value('float', value)
    if isinstance(current, str):
        return coerce_value('str', value)
    if isinstance(current, list) and current and isinstance(current[0], float):
        return coerce_value('floats', value)
    return value


def handshake_parameters(
    stack: Stack, *, observers: int = 0, recorder: bool = False
) -> dict[str, dict[str, object]]:
    """Start-up handshake parameters of every node: ``{node: {parameter: value}}``.

    The plant gets :func:`lockstep_parameters`; every responder gets
    ``handshake.subscribers`` (its per-sample writers and how many readers each must be matched
    to before it acknowledges samples: see :class:`gpc_ros.nodes.gates.ReadyGate`).
    ``observers`` counts extra readers of ``y``, ``u``, ``u_applied`` and ``model``. The
    supervisor also gets ``disturbance_samples``, the samples of the scenario's plant events,
    where the in-process loop calls its ``note_disturbance`` (the monitor's trend restarts).
    """
    rec = 1 if recorder else 0
    adaptive = stack.estimator is not None
    sup = stack.supervisor is not None
    nodes: dict[str, dict[str, int]] = {
        'controller': {'u': 1 + sup + observers + rec},
        'scenario': {'setpoint': 1 + adaptive + sup + rec},
    }
    if adaptive:  # the controller, and the supervisor without the backup PI
        reads = 1 + (sup and supervisor_model_topic(stack.settings) == 'model')
        nodes['estimator'] = {'model': reads + observers + rec}
    if sup:
        # the decisions are rare: a reader matched late would miss one for good
        nodes['supervisor'] = {'supervisor/performance': rec, 'supervisor/decision': rec}
    if sup and stack.settings.backup.enabled:
        nodes['controller']['controller/supervised'] = 1  # the supervisor's model report
    out: dict[str, dict[str, object]] = {
        node: {'handshake.subscribers': [f'{t}:{n}' for t, n in counts.items()]}
        for node, counts in nodes.items()
    }
    out['plant'] = lockstep_parameters(stack, observers=observers, recorder=recorder)
    events = stack.schedule.disturbance_samples()
    if sup and events:  # (an empty list has no type in a params file: left at its default)
        out['supervisor']['disturbance_samples'] = events
    if recorder:
        # The recorder's side of the flow control the plant waits on (lockstep.credit_topic).
        out['recorder'] = {'credit_topic': 'recorder/written'}
    return out
