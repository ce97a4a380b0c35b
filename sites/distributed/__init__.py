"""rths.sites.distributed: the sites as processes joined over zenoh.

``numerical``     the numerical site: the structure, its integrator and the ground motion
``experimental``  the experimental site: the lab's setup, its controller and its limits
``coordinator``   the life of a test across its sites (propose, validate, execute)
``actor``         ActorSite: the lab's LocalSite served to the numerical site over zenoh
``shadow``        ShadowSite: the numerical site's stand-in for a remote experimental site (one per lab)
``link_check``    the pre-test check: the partition's critical delay against the measured links
``wan``           an emulated wide-area link between two local peers (a user-space relay)
``predicted``     the ``predicted`` policy: a Smith predictor across a long link
``secure``        a site's zenoh session with the test's certificates and access rules
``inprocess``     the same test in one process (what a lockstep run over zenoh must reproduce)
"""
