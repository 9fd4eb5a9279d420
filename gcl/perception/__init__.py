"""gcl.perception"""
