"""gcl.envs"""
