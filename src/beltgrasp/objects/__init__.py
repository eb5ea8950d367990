"""Object models and databases, novel objects, and the paper's clutter scenarios."""
