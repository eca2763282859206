"""The numbers the compiled engine writes and reads: commands, running actions, condition opcodes.

The genome arena (:mod:`marbctl.engine.arena`) compiles automata into these codes, the kernel
(:mod:`marbctl.engine.kernel`) runs them, and a cycle's genome events
(:mod:`marbctl.engine.events`) apply the rule of a genome change with them; they live apart so
that each of the three can import them without importing another.
"""

# Commands, in the compiled ``states[..., 1]``.
MOVE = 0
TURN_LEFT = 1
TURN_RIGHT = 2
STOP = 3
IDLE = 4

# Running actions: none, or the command + 1 of Move/TurnLeft/TurnRight.
ACT_NONE = 0
ACT_MOVE = 1
ACT_LEFT = 2
ACT_RIGHT = 3

# Condition opcodes. Comparisons follow marbctl.model.condition.OPERATORS; their operands x, y are
# a number 1..255, or -k for the sensor h_k.
OP_FALSE = 0
OP_TRUE = 1
OP_LT = 2
OP_GT = 3
OP_LE = 4
OP_GE = 5
OP_EQ = 6
OP_NE = 7
OP_SIM = 8
OP_DISSIM = 9
OP_AND = 10
OP_OR = 11
