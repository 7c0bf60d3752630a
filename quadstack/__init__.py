"""quadstack: the command line and the lockstep SITL runner that wires `sim` to `flightstack`.

A quadstack process runs one flight loop of 3x3 to 9x9 matrices, too small for OpenBLAS to split across
threads; its worker threads would only spin. They did, about 0.1 s on the second core after every flight
stack's set-up (scipy's expm in the reference prefilter wakes them), which is the core the flight log's
writer and the other vehicles' processes need. So BLAS runs single-threaded here unless the environment
says otherwise. This must happen before numpy is first imported, which is why it lives in this file.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
