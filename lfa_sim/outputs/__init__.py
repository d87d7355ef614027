"""What the instrument's data become: the NeXus recording, the files the commands write, the
plots, the measures an experimenter takes of the data, and sweeps of many runs."""
