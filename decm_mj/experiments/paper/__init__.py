"""The paper's experiments (``decm-mj paper``): its studies, how they fly, what they claim."""
