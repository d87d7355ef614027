"""lfa-zmq/1.2 over ZeroMQ: who is admitted and what the server knows of
each peer (:mod:`.admission`), the recording into a NeXus file (:mod:`.recorder`), and the server that
serves the device with its options (:mod:`.serving`, :mod:`.options`)."""
