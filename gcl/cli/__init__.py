"""gcl.cli"""
