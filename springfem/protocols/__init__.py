"""Experimental protocols built on relax: shaping (more arrive with later issues)."""
