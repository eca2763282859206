"""The MARB genome, pure Python: conditions, automata, mutation and reproduction (MODEL.md §1-§6)."""
