"""From the store to tables, figures, automaton views and trajectories."""
