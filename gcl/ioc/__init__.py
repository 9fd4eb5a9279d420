"""gcl.ioc"""
