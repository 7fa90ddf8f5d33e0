"""The arm behind one interface; ``ur_rtde`` drives a real UR5, ``sim`` the simulated cell."""
