"""Experimental protocols built on relax: shaping, bistability survey, continuation, hysteresis."""
