"""The simulated hydraulic rig (issue 4): empty until then."""
