import os
import sys

# The golden vectors were made with oneDNN's AVX2 convolution kernels; on a CPU with AVX-512
# it would take others that round differently (up to 5e-5 relative on the prob volumes), so
# the regeneration checks pin the same kernels (adrmvs/make_goldens.py does too).
os.environ.setdefault("ONEDNN_MAX_CPU_ISA", "AVX2")

import torch  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
torch.set_num_threads(2)
