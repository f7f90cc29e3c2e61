"""Who may write what in a secure formation: the roles a certificate names.

A formation certificate (``scripts/certs.sh host DIR NAME ROLE...``) names one or more roles
as URIs ``urn:triflex:role:ROLE`` in its subject alternative names.  The roles are:

``simulator``
    the hub: ``agent<i>/range_bearing``, ``ground_truth``, ``/clock``;
``agent<K>``
    agent K (and relay K, on the same robot): ``agent<K>/cmd_vel``;
``monitor``
    the monitor (and its recorder): ``metrics``;
``operator``
    a person at a console: the requests that change a formation node's state
    (``ros2 param set``: ``set_parameters`` and every service but the read-only ones);
``viewer``
    reads only (``ros2 topic echo``).

A topic has an owner when its name ends as one of the formation's topics above, in any
namespace (``rt/f1/agent2/cmd_vel`` is agent 2's); a service request to a formation node
(``simulator``, ``monitor``, ``recorder``, ``agent<K>``, ``relay<K>``) is the operator's
unless the service only reads (:data:`READ_ONLY_SERVICES`); a service reply is the node's
own role's.  Every other topic is open to any member: ``rosout``, ``parameter_events``,
``diagnostics`` (each node writes its own status there), a relay's ``base_cmd_vel``, a
user's own topics.  Reading is open to every member: what a role gives is the right to write.

The names are DDS topic names as the RMW writes them (``rt/`` topics, ``rq/`` requests,
``rr/`` replies: docs/security.md).  Plain data and string work: no ROS, no I/O.
"""

from __future__ import annotations

import re
from typing import FrozenSet, Iterable, List, Optional, Tuple

__all__ = ['ROLE_URI', 'FIXED_ROLES', 'READ_ONLY_SERVICES', 'role_problem', 'check_roles',
           'roles_of_uris', 'node_role', 'owner', 'may_write']

#: How a certificate names a role: a URI subject alternative name, this prefix and the role.
ROLE_URI = 'urn:triflex:role:'
#: The roles other than the numbered agents'.
FIXED_ROLES = ('simulator', 'monitor', 'operator', 'viewer')
#: Services of a formation node any member may call: they read, they change nothing.
READ_ONLY_SERVICES = frozenset({'describe_parameters', 'get_parameters', 'get_parameter_types',
                                'list_parameters', 'get_type_description'})

_NUMBERED = re.compile(r'(agent|relay)([1-9][0-9]{0,8})')
#: The last part of a formation topic's name -> its owner; ``None``: agent<K> from the name.
_OWNED = {'cmd_vel': None, 'range_bearing': 'simulator', 'ground_truth': 'simulator',
          'clock': 'simulator', 'metrics': 'monitor'}
_SERVICE_SUFFIX = {'rq': 'Request', 'rr': 'Reply'}


def role_problem(role: str) -> Optional[str]:
    """Why ``role`` is not a role (one line), or None."""
    match = _NUMBERED.fullmatch(role)
    if role in FIXED_ROLES or (match and match.group(1) == 'agent'):
        return None
    return (f"no role {role!r}: the roles are {', '.join(FIXED_ROLES)} and agentK "
            '(K = 1, 2, ...: agent K and its relay)')


def check_roles(roles: Iterable[str]) -> Tuple[str, ...]:
    """Return ``roles`` checked, in order and without repeats.

    Raises
    ------
    ValueError
        If there is none or one is not a role (:func:`role_problem`).
    """
    out: List[str] = []
    for role in roles:
        problem = role_problem(role)
        if problem:
            raise ValueError(problem)
        if role not in out:
            out.append(role)
    if not out:
        raise ValueError('a certificate names at least one role (viewer: read only)')
    return tuple(out)


def roles_of_uris(uris: Iterable[str]) -> FrozenSet[str]:
    """Return the roles named by a certificate's URI names (unknown ones left out)."""
    return frozenset(u[len(ROLE_URI):] for u in uris
                     if u.startswith(ROLE_URI) and role_problem(u[len(ROLE_URI):]) is None)


def node_role(node: str) -> Optional[str]:
    """Return the role that runs formation node ``node`` (no namespace), or None.

    ``agent2`` and ``relay2`` are ``agent2``'s; ``recorder`` is the monitor's.
    """
    if node in ('simulator', 'monitor'):
        return node
    if node == 'recorder':
        return 'monitor'
    match = _NUMBERED.fullmatch(node)
    return f'agent{match.group(2)}' if match else None


def owner(topic: str) -> Optional[str]:
    """Return the role that alone may write DDS topic ``topic``, or None if any member may.

    See the module's text for the rules.
    """
    kind, _, name = topic.partition('/')
    parts = name.split('/')
    if kind == 'rt':
        last = parts[-1]
        if last not in _OWNED:
            return None
        if last in ('cmd_vel', 'range_bearing'):
            agent = parts[-2] if len(parts) > 1 else ''
            match = _NUMBERED.fullmatch(agent)
            if not match or match.group(1) != 'agent':
                return None
            return agent if last == 'cmd_vel' else 'simulator'
        return _OWNED[last]
    suffix = _SERVICE_SUFFIX.get(kind)
    if suffix is None or len(parts) < 2 or not parts[-1].endswith(suffix):
        return None
    role = node_role(parts[-2])
    if role is None:
        return None
    if kind == 'rr':
        return role
    return None if parts[-1][:-len(suffix)] in READ_ONLY_SERVICES else 'operator'


def may_write(roles: Iterable[str], topic: str) -> bool:
    """Whether a holder of ``roles`` may write DDS topic ``topic`` (:func:`owner`)."""
    who = owner(topic)
    return who is None or who in roles
