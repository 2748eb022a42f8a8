"""Scripted controllers built on the environment: greedy, random and Olfati-Saber flocking."""
