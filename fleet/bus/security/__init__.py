"""Authentication and access control of the helilab bus: a lab security file -> zenoh settings.

A security file (YAML) describes one process's side of zenoh's security; paths are relative
to the file::

    identity: {user: controller, password_file: secrets/controller.pass}  # this process's credentials
    users_file: secrets/users.txt        # router side: "user:password" lines (zenoh usrpwd dictionary)
    tls: {ca: certs/ca.pem, cert: certs/router.pem, key: certs/router.key, mutual: true}
    acl:                                 # router side: who may command the rigs
      controllers: [controller]          # usrpwd user names and/or TLS certificate common names
      fleets: ["*"]                      # fleets the controllers may command ("*": every fleet)
      open: []                           # extra key expressions everybody may publish on
      rigs: {heli1: [rig1]}              # optional: who alone may speak for each vehicle's rig
      readers:                           # optional, needs rigs (reading is restricted with rigs)
        monitors: [dashboard]            # read everything but run configurations; may publish abort only
        needs: {heli2: [heli1]}          # heli2's rig identities may also read heli1's state and z

Modules, one job each: :mod:`.spec` (the typed model of the document, pydantic like every
configuration file; ``fleet schema security``), :mod:`.file` (files, certificates and passwords
checked, the validated :class:`Security`, :func:`load_security`),
:mod:`.acl` (the zenoh ACL rules generated from ``acl``), :mod:`.endpoints` (``tcp/`` ->
``tls/``), :mod:`.redact` (secrets out of reprs and logs).

What zenoh 1.10 does with them (checked on loopback by ``tests/test_bus_security.py``):

* **usrpwd** -- a router with ``transport/auth/usrpwd/dictionary_file`` closes the transport
  of a client that brings no credentials (on InitSyn) or a wrong user or password (on OpenSyn):
  ``zenoh.open`` of a client raises "Unable to connect to any of [...]". A *peer* session
  opens anyway, but without any link to the router. The password is never sent in clear
  (HMAC over a nonce), but plain TCP is neither encrypted nor does it authenticate the router.
* **TLS** -- the router presents ``listen_certificate``; a client checks it against
  ``root_ca_certificate`` and the name in ``tls/<host>:<port>`` against the certificate's
  SAN (DNS name or IP address; the CN is not used). With ``enable_mtls`` the router
  demands a client certificate signed by its CA, and the *client* must set ``enable_mtls``
  too or it sends no certificate (rejected with "CertificateRequired").
* **access control** is enforced by the router on every message it receives (ingress) and
  delivers (egress), default deny: see :mod:`.acl`.
  Subjects: the user names of the usrpwd dictionary (``users_file``) and/or the common
  names of client certificates (``tls.mutual``); with both, a controller must match in both
  (its user name *and* its certificate CN are the controller name).
* with TLS, ``transport/link/protocols: ["tls"]`` makes zenoh refuse any tcp endpoint
  ("Unsupported protocol: tcp"), so no plain listener can be added by mistake.
* zenoh logs its whole configuration, password included, at DEBUG level
  (target ``zenoh::api::session``): start zenoh's log with :func:`init_zenoh_log`, which caps
  that target at INFO whatever ``RUST_LOG`` says. ``str(zenoh.Config)`` shows the password too.

Secrets (passwords) are read from files, held as :class:`Secret` (whose ``repr`` is ``'***'``)
and never put into log records, exception messages or reprs.
"""

from .acl import ACL_MESSAGES, ALLOW_LISTED, OPEN_KEYS, PROTECTED_PUT, PROTECTED_REPLY, REPORT_PUT, RIG_PUT, \
    RIG_REPLY, Acl, access_control
from .endpoints import endpoint_scheme, secure_endpoint, secure_endpoints
from .file import ROLES, Identity, Security, SecurityConfigError, Tls, load_security, security_from_mapping
from .redact import Secret, init_zenoh_log, redact, safe_rust_log

__all__ = ["ACL_MESSAGES", "ALLOW_LISTED", "OPEN_KEYS", "PROTECTED_PUT", "PROTECTED_REPLY", "REPORT_PUT", "RIG_PUT",
           "RIG_REPLY", "ROLES", "Acl", "Identity", "Secret", "Security", "SecurityConfigError", "Tls",
           "access_control", "endpoint_scheme", "init_zenoh_log", "load_security", "redact", "safe_rust_log",
           "secure_endpoint", "secure_endpoints", "security_from_mapping"]
