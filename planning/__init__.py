"""Planning: roadmap, transition model (physics rollouts), CaSCo search, heuristics, baselines, goals."""
