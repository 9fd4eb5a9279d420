"""gcl.policy"""
