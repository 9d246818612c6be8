"""The paper's learning loop (Sections II-III): one iteration, a run of it, its data sources, the
teachers coupled to the net, and the loop on a live robot."""
