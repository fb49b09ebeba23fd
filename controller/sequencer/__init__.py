"""Algorithm 1 of the paper as a pure state machine, ticked at a fixed rate with time as an argument.

    for each hole:
      RETRACT        feeder telescope and rock drill back to their retract setpoints
      (plan)         IK for the hole, a Ruckig move, the workspace check (else skip the hole)
      MOVE           sample θ_d(t), θ̇_d(t) → PID + feed-forward per joint, until |θ_t − θ_c| ≤ θ_tol
      APPROACH       extend the feeder telescope, fast then creeping, until the front is on the rock
      COLLAR         percussion, rotation, flushing on; feed slowly for the collaring depth
      DRILL          feed to the hole's depth
      RETRACT_DRILL  rock drill back to its start; next hole

Safety first: every tick, in every phase, the :class:`~controller.sequencer.safety.SafetyMonitor`
checks the machine against what is commanded before the phase acts; a trip stops the boom in that
same cycle (valves 0, motion enable off) and the phase cannot override it. The e-stop (the
machine's button or the operator's command) latches in any phase, idle and done included; only
:meth:`Sequencer.reset` clears it, and a reset moves nothing (afterwards: idle, or paused with
the round to resume). :meth:`Sequencer.abort` ends the round in every state, a latched e-stop
included. A machine in manual gets no valve commands at all. Rock contact during a move is a
fault. A hole that cannot be reached, moved to without entering the workspace margin, or
collared, is skipped with its reason and the round goes on.

Outputs are valve commands in ±10000 for the seven joints and the rock-drill feed, and the drill
functions. Events (round and hole transitions, typed by :mod:`controller.wire`) queue in
:attr:`Sequencer.events`.

Modules, each built on the one before:

- :mod:`.types`: the phases, the tick's feedback and outputs, a hole, an emitted event;
- :mod:`.safety`: the safety monitor, checked before every phase acts;
- :mod:`.moves`: pure move planning (Ruckig legs that keep off the face);
- :mod:`.state`: what a round holds and its transitions (enter a phase, stop, skip, emit);
- :mod:`.phases`: one method per phase of Algorithm 1;
- :mod:`.machine`: the :class:`Sequencer`: operator commands and the cycle.
"""

from controller.sequencer.machine import Sequencer
from controller.sequencer.types import (
    ACTIVE,
    STOPPED,
    Emitted,
    Feedback,
    HoleTarget,
    Outputs,
    Phase,
)

__all__ = [
    "ACTIVE",
    "STOPPED",
    "Emitted",
    "Feedback",
    "HoleTarget",
    "Outputs",
    "Phase",
    "Sequencer",
]
