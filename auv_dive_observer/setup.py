from setuptools import setup

package_name = 'auv_dive_observer'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    package_data={package_name: ['py.typed', 'stored_gains.json']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='AUV dive SIL maintainers',
    maintainer_email='auv-dive@example.org',
    description='NROO (nonlinear reduced-order observer) and full-order observer for AUV diving, with LMI gain synthesis, and the observer node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'observer_node = auv_dive_observer.node:main'
        ],
    },
)
