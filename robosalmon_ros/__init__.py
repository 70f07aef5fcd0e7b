"""robosalmon_ros: ROS 2 autonomy stack and simulator for the RoboSalmon biomimetic AUV."""

import os

# Our matrices are 2x2 to 6x6: an OpenBLAS thread pool only spins, and with six node processes
# on two cores it takes CPU from the tick. Set before numpy is first imported.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

__version__ = '0.1.0'
