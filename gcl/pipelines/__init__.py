"""gcl.pipelines"""
